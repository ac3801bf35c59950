"""Both eyes' gaze as one value: :class:`StereoGaze`, per eye in pixels, with its normalised form.

A gaze point is in full-resolution pixels of its own eye's camera image (origin at the top-left
corner of the top-left pixel, +x right, +y down). Its normalised form maps the image's outer edges
to -1 and +1: ``u = 2 x / W - 1``, ``v = 2 y / H - 1`` (:func:`dualres.data.vision.image.
normalize_gaze`), the form the gaze network predicts.

Shards (and the evaluator's networks) carry both eyes packed, left then right:
``[left x, left y, right x, right y]`` (columns ``gaze_px`` in pixels and ``gaze`` normalised).
:meth:`StereoGaze.from_packed`, :meth:`~StereoGaze.packed`, :meth:`~StereoGaze.from_normalised`
and :meth:`~StereoGaze.normalised` are the only code that knows that layout. A StereoGaze holds
one step (each eye (2,)) or many (each eye (N, 2)); every method works on either.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .image import Size, denormalize_gaze, normalize_gaze

EYES = ("left", "right")  # the eyes in packed order


@dataclass(frozen=True)
class StereoGaze:
    """The gaze of both eyes, full-resolution pixels of each eye's image of ``frame_size``."""

    left: np.ndarray  # (..., 2) float64 px of the left image
    right: np.ndarray  # (..., 2) float64 px of the right image
    frame_size: Size  # (width, height) of both images

    @classmethod
    def from_packed(cls, packed_px: Sequence[float] | np.ndarray, frame_size: Size) -> StereoGaze:
        """From ``[lx, ly, rx, ry]`` pixels, (4,) or (N, 4) (the shards' ``gaze_px`` layout)."""
        packed = np.asarray(packed_px, np.float64)
        return cls(packed[..., 0:2], packed[..., 2:4], frame_size)

    @classmethod
    def from_normalised(
        cls, packed_norm: Sequence[float] | np.ndarray, frame_size: Size
    ) -> StereoGaze:
        """From ``[lu, lv, ru, rv]`` in [-1, 1] (the shards' ``gaze`` column, the gaze network's
        output), placed on images of ``frame_size``."""
        packed = np.asarray(packed_norm, np.float64)
        return cls(
            denormalize_gaze(packed[..., 0:2], frame_size),
            denormalize_gaze(packed[..., 2:4], frame_size),
            frame_size,
        )

    @classmethod
    def offset_from_normalised(
        cls, packed_delta: Sequence[float] | np.ndarray, frame_size: Size
    ) -> StereoGaze:
        """A displacement in the normalised form, packed ``[ldu, ldv, rdu, rdv]`` (e.g. a
        prediction less its target), as pixels of each eye's image of ``frame_size``: one
        normalised unit is half the image's width (height)."""
        delta = np.asarray(packed_delta)
        half = np.array(frame_size, np.float64) / 2.0
        return cls(delta[..., 0:2] * half, delta[..., 2:4] * half, frame_size)

    @property
    def eyes(self) -> tuple[np.ndarray, np.ndarray]:
        """(left, right), in packed order."""
        return self.left, self.right

    def eye(self, name: str) -> np.ndarray:
        """One eye's points by name ("left" or "right")."""
        if name not in EYES:
            raise ValueError(f"eye must be 'left' or 'right', got {name!r}")
        return self.left if name == "left" else self.right

    def packed(self) -> np.ndarray:
        """``[lx, ly, rx, ry]`` pixels, float64, (4,) or (N, 4)."""
        return np.concatenate([self.left, self.right], axis=-1)

    def normalised(self) -> np.ndarray:
        """``[lu, lv, ru, rv]`` in [-1, 1] of each eye's image, float32, (4,) or (N, 4)."""
        return np.concatenate(
            [
                normalize_gaze(self.left, self.frame_size),
                normalize_gaze(self.right, self.frame_size),
            ],
            axis=-1,
        )

    def at(self, steps: int | slice | np.ndarray) -> StereoGaze:
        """The gaze at some steps (an index, a slice, or an index or boolean array)."""
        return StereoGaze(self.left[steps], self.right[steps], self.frame_size)

    def shifted(self, packed_px: Sequence[float] | np.ndarray) -> StereoGaze:
        """Each eye moved by a displacement, packed ``[ldx, ldy, rdx, rdy]`` pixels."""
        return StereoGaze.from_packed(
            self.packed() + np.asarray(packed_px, np.float64), self.frame_size
        )


__all__ = ["EYES", "StereoGaze"]
