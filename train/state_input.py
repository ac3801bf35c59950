"""The simulator's privileged state as a network input (rung R2) and as an auxiliary target.

Both read the ``sim_state`` column (:data:`dualres.data.contract.SIM_STATE_FIELDS`, 22 values in
metres and quaternions), which only exports of ``dualres-sim record --state`` logs carry. These
are departures from the paper, whose networks see images only (docs/train.md):

- :class:`StateTrunk` replaces a network's image trunk with an MLP on geometric features of the
  state (the floor the image policies are measured against, docs/results.md);
- :func:`aux_targets` are what a foveated trunk also learns to predict when
  ``aux_state_weight > 0``: the hand-to-grasp-point and tip-to-eye offsets, both visible in the
  crop, in centimetres. The auxiliary head is used in training only.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from dualres.data.contract import SIM_STATE_DIM, SIM_STATE_FIELDS

CM = 100.0  # metres -> centimetres: offsets of a few cm become values of order 1
AUX_DIM = 6  # grasp point - hand (3), thread tip - eye centre (3), cm
STATE_FEATURES = 25  # see state_features
STATE_UNITS = 256  # width of the state MLP's two layers


def _offsets() -> dict[str, slice]:
    out, at = {}, 0
    for name, width in SIM_STATE_FIELDS:
        out[name] = slice(at, at + width)
        at += width
    assert at == SIM_STATE_DIM
    return out


FIELD = _offsets()


def _field(state: Tensor, name: str) -> Tensor:
    return state[:, FIELD[name]]


def aux_targets(state: Tensor) -> Tensor:
    """(B, AUX_DIM): grasp point minus hand position and thread tip minus eye centre, cm."""
    state = state.float()
    return torch.cat(
        [
            (_field(state, "grasp_point") - _field(state, "ee_position")) * CM,
            (_field(state, "thread_tip") - _field(state, "eye_position")) * CM,
        ],
        dim=1,
    )


def state_features(state: Tensor) -> Tensor:
    """(B, STATE_FEATURES): the offsets a policy needs, in cm, then the orientations, the hand
    position (dm), the finger opening (cm) and the grasped flag."""
    state = state.float()
    ee, eye = _field(state, "ee_position"), _field(state, "eye_position")
    tip = _field(state, "thread_tip")
    feats = [
        aux_targets(state),
        (eye - ee) * CM,
        (tip - ee) * CM,
        _field(state, "ee_orientation"),
        _field(state, "eye_orientation"),
        ee * 10.0,
        _field(state, "gripper_opening_m") * CM,
        _field(state, "grasped"),
    ]
    return torch.cat(feats, dim=1)


class StateTrunk(nn.Module):
    """Two ReLU layers on :func:`state_features` (in place of an image trunk)."""

    def __init__(self, units: int = STATE_UNITS) -> None:
        super().__init__()
        self.out_features = units
        self.net = nn.Sequential(
            nn.Linear(STATE_FEATURES, units),
            nn.ReLU(inplace=True),
            nn.Linear(units, units),
            nn.ReLU(inplace=True),
        )

    def forward(self, state: Tensor) -> Tensor:
        out: Tensor = self.net(state_features(state))
        return out
