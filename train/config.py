"""Training configuration: one dataclass whose defaults are the paper's, profiles, and ablations.

The eight networks of the paper (Algorithm 1) and what each one sees are described by
:class:`NetSpec`; :func:`network_specs` turns a config (and its ablation, one of the paper's
Table I variants) into the dictionary of networks to train.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from dualres.data.errors import UsageError
from dualres.data.labels.segmentation import ThresholdRule
from dualres.data.shards import columns as S
from dualres.data.shards.columns import FULL as FULL_FRAMES

# Network names, in Algorithm 1's order of appearance.
GAZE = "gaze"  # rho: mixture density network over both eyes' gaze points
FAST = "fast"  # pi_fast: fast action
SLOW = "slow"  # pi_slow: slow action, standard steps
RECOVERY = "recovery"  # pi_rec: slow action, recovery steps
GRIPPER = "gripper"  # pi_gp: gripper open/close
RECOVERY_CLASSIFIER = "recovery_classifier"  # theta: is this a failure state?
RECOVERY_STEPS = "recovery_steps"  # psi: how many recovery steps to run
SPEED_CLASSIFIER = "speed_classifier"  # phi: fast or slow action?
ALL_NETWORKS = (
    GAZE,
    FAST,
    SLOW,
    RECOVERY,
    GRIPPER,
    RECOVERY_CLASSIFIER,
    RECOVERY_STEPS,
    SPEED_CLASSIFIER,
)
GAZE_REFINE = "gaze_refine"  # not the paper's: the fixation point inside the fovea (gaze_refine.py)
KNOWN_NETWORKS = (*ALL_NETWORKS, GAZE_REFINE)

# Inputs a network can see.
# PERIPHERY, FOVEA and FULL are also the shard columns that hold those inputs.
PERIPHERY = S.PERIPHERY  # both frames resized to 128x72 (C, 72, 128)
FOVEA = S.FOVEA  # 142x120 crops at each eye's gaze (C, 120, 142)
BOTH = "fovea+periphery"  # a foveated and a peripheral trunk, features concatenated
FULL = FULL_FRAMES  # whole 1280x720 frames (C, 720, 1280): the "no gaze 1280x720" variant
STATE = S.SIM_STATE  # the simulator's privileged state (rung R2; exports with --state only)

# Paper Table I variants -> (description, shard variant the run needs). The shard variant is
# compared with the manifest's "variant"; the threshold variants need shards exported with
# `dualres-annotate --threshold-rule RULE`, compared with the manifest's threshold rule.
ABLATIONS: dict[str, str] = {
    "proposed": "the proposed method (Table I a)",
    "no_gaze_128x72": "without gaze, every network on the 128x72 periphery (Table I b)",
    "no_gaze_1280x720": "without gaze, every network on the 1280x720 frames (Table I b)",
    "no_action_separation": "one action network on the periphery for all steps (Table I c)",
    "threshold_mu1": "speed threshold mu1 (Table I c, 0.00208 in the paper)",
    "threshold_mu1_plus_sigma1": "speed threshold mu1 + sigma1 (Table I c, 0.00364)",
    "threshold_mu2_minus_half_sigma2": "speed threshold mu2 - sigma2/2 (Table I c, 0.00790)",
    "threshold_mu2": "speed threshold mu2 (Table I c, 0.00985)",
    "fast_from_fovea": "fast action from the fovea (Table I d)",
    "fast_from_fovea_periphery": "fast action from fovea + periphery (Table I d)",
    "slow_from_fovea_periphery": "slow action from fovea + periphery (Table I d)",
    "one_network_standard_recovery": "standard and recovery slow action in one network (Table I e)",
    "no_recovery_step_predictor": "no recovery step predictor: one recovery step per firing (I e)",
    "half_resolution": "fovea cropped from 640x360 frames (Table I f)",
    "left_camera_only": "left camera only, 3 input channels (Table I g)",
    "privileged_state": "rung R2, not the paper: every network on the simulator's state "
    "(an MLP instead of the trunk; shards exported with --state), no gaze network",
}
SHARD_VARIANT: dict[str, str] = {  # ablation -> manifest "variant" it needs (default "dual")
    "no_gaze_128x72": "periphery",
    "no_gaze_1280x720": "full",
    "half_resolution": "half",
    "left_camera_only": "mono",
}
THRESHOLD_RULE: dict[str, str] = {  # ablation -> manifest threshold rule it needs
    "threshold_mu1": ThresholdRule.MU1.value,
    "threshold_mu1_plus_sigma1": ThresholdRule.MU1_PLUS_SIGMA1.value,
    "threshold_mu2_minus_half_sigma2": ThresholdRule.MU2_MINUS_HALF_SIGMA2.value,
    "threshold_mu2": ThresholdRule.MU2.value,
}


NO_REFINEMENT = ("no_gaze_128x72", "no_gaze_1280x720", "half_resolution", "privileged_state")
FOVEA_JITTER = ("gaze_residuals", "gaussian", "uniform", "none")
GRIPPER_LABELS = ("command", "grasp_window")  # see dualres.train.phases.grasp_window
LR_SCHEDULES = ("constant", "cosine")
GAZE_DECODINGS = ("per_eye", "stereo")


@dataclass
class TrainConfig:
    """Everything a training run depends on. Defaults are the paper's (appendix B)."""

    ablation: str = "proposed"  # one of ABLATIONS
    epochs: int = 30  # passes over each network's training samples
    batch_size: int = 64  # samples per optimisation step
    learning_rate: float = 1e-4  # RAdam step size
    weight_decay: float = 0.0  # RAdam weight decay
    fc_units: int = 200  # width of every fully connected layer
    action_fc_layers: int = 3  # FC layers of the four action networks (incl. the output layer)
    other_fc_layers: int = 2  # FC layers of the gaze MDN and the classifiers
    periphery_channels: tuple[int, ...] = (32, 32, 32)  # conv widths before the spatial softmax
    fovea_channels: tuple[int, ...] = (16, 32, 32, 64)  # one conv block (conv+pool/2) per entry
    fovea_first_stride: int = 2  # stride of the foveated trunk's first conv (1: as first built)
    mdn_components: int = 5  # Gaussian components per eye of the gaze MDN (not given in the paper)
    action_l1_weight: float = 1.0  # weight of L1 in the action loss (kim2020using: not given)
    action_l2_weight: float = 1.0  # weight of L2 (squared error) in the action loss
    recovery_steps_scale: float = 10.0  # steps per unit of the step predictor's regression output
    use_proprio: bool = False  # feed the end-effector pose to every network (paper: images only)
    recovery_policy_steps: str = "slow"  # which recovery steps train pi_rec: "slow" or "all"
    max_train_batches: int | None = None  # cap on optimisation steps per network and epoch
    max_val_batches: int | None = None  # cap on validation batches per network and epoch
    metrics_max_samples: int | None = None  # cap on rows per split for the accuracy/gaze metrics
    num_workers: int = 0  # DataLoader worker processes
    seed: int = 0  # base seed; each network derives its own (initialisation, shuffling, jitter)
    early_stopping_patience: int = 0  # stop a network after this many epochs without a better
    # validation loss (0: run every epoch)
    action_normalisation: str = "per_network"  # "per_network": each action network's own
    # training rows' mean/std (fast actions are ~5x slow ones); "global": the manifest's overall
    fovea_jitter: str = "gaze_residuals"  # fovea crop centre displaced around the recorded gaze:
    # "gaze_residuals" (drawn from the trained gaze net's validation errors), "gaussian", "none"
    fovea_jitter_px: float = 20.0  # "gaussian": standard deviation per axis, full-res px;
    # "uniform": half-width per axis (each eye its own draw)
    fovea_jitter_scale: float = 1.0  # "gaze_residuals": residuals are multiplied by this
    gripper_labels: str = "command"  # the gripper network's target: "command" (the operator's
    # command, as the paper) or "grasp_window" (open steps within grasp_window_m of where the
    # operator then closed also count as "close"; a departure, docs/train.md)
    grasp_window_m: float = 0.003  # "grasp_window": distance to the close point, m (inclusive)
    gripper_positive_weight: float = 1.0  # weight of "close" rows in the gripper's loss
    gripper_offtarget_fraction: float = 0.0  # > 0: this fraction of the gripper network's open
    # training reads get another step's off-target crop, labelled "open" (dualres.train.offtarget;
    # a departure: the operator's gaze is always on the thread when closing)
    gripper_threshold: float | None = 0.5  # P(close) above which the gripper closes; None:
    # the threshold that detects the most validation close onsets (dualres.train.offline_metrics)
    recovery_positive_weight: float = 1.0  # weight of failure rows in the recovery classifier's
    # loss (a departure when not 1)
    recovery_threshold: float | None = 0.5  # P(failure) above which a recovery starts
    # (Algorithm 1: 0.5); None: the one that detects the most validation failure windows for the
    # fewest false starts (dualres.train.failure_windows; a departure)
    proprio_networks: tuple[str, ...] = ()  # these networks' heads also see the end-effector
    # pose, as use_proprio gives every network (a departure: the paper's inputs are images only)
    proprio_normalisation: bool = False  # True: a head that sees the pose sees it standardised
    # with the training rows' mean and std (stored in the checkpoint); False: in m and quaternion
    # units, as the runs before it (a 7 mm height difference is then 0.007 of an input)
    proprio_fourier_octaves: int = 0  # > 0: a head that sees the pose also sees sin and cos of
    # the hand's position at this many wavelengths, 4 mm doubling (dualres.train.networks;
    # Fourier features, a departure: standardised, 7 mm of height is 0.25 of an input)
    fovea_position_networks: tuple[str, ...] = ()  # these fovea networks' heads also see where
    # the fovea was cut: each eye's crop centre in [-1, 1] of its image (the stereo gaze locates
    # the fixated point in 3-D; a departure: the paper's slow networks see the crop only)
    gripper_state_networks: tuple[str, ...] = ()  # these networks' heads also see the gripper
    # command in force (the previous step's): e.g. the gaze network, whose fixation moves from the
    # thread to the needle's eye once the thread is held (a departure: the paper's gaze predictor
    # sees the periphery only)
    gaze_decoding: str = "per_eye"  # the gaze MDN's point: "per_eye" (each eye's most probable
    # component, the paper's) or "stereo" (both eyes' components chosen together under the
    # disparity of the training gaze: losses.mdn_point; a departure)
    gaze_refinement_steps: int = 0  # > 0: train gaze_refine, which moves the fovea from the gaze
    # predictor's point to where it sees the fixation point, this many times per control step
    # (dualres.train.gaze_refine; a departure: the paper crops at the predictor's output)
    gaze_refine_jitter_px: float = 48.0  # gaze_refine's training crops: U(-w, w) px per axis and
    # eye from the recorded gaze (at most the export's fovea margin)
    lr_schedule: str = "constant"  # "constant" (the paper) or "cosine" (to 1 % over the epochs)
    aux_state_weight: float = 0.0  # > 0: the trunks of aux_state_networks also predict the
    # simulator's hand-to-grasp and tip-to-eye offsets (dualres.train.state_input), this weight
    # times their mean squared error (cm) added to the training loss (a departure; sim only)
    aux_state_networks: tuple[str, ...] = ()
    exclude_missed_attempts: bool = False  # True: the slow and recovery-free policies do not
    # train on the align/insert steps of attempts that ended in a failure window (aimed past the
    # eye; dualres.train.phases.missed_attempt_rows). A departure: the paper removes the failure
    # steps only
    threads: int | None = None  # torch CPU threads (None: torch's default)
    networks: tuple[str, ...] = ()  # train only these networks (empty: all the ablation needs)
    extra: dict[str, Any] = field(default_factory=dict)  # free notes saved with the run

    def __post_init__(self) -> None:
        if self.ablation not in ABLATIONS:
            known = ", ".join(ABLATIONS)
            raise UsageError(f"unknown ablation {self.ablation!r}; choose one of: {known}")
        self._check_model_options()
        if self.recovery_policy_steps not in ("slow", "all"):
            raise UsageError(
                f"recovery_policy_steps must be 'slow' or 'all', got {self.recovery_policy_steps!r}"
            )
        self._check_training_options()
        for field_name in (
            "networks",
            "proprio_networks",
            "aux_state_networks",
            "fovea_position_networks",
            "gripper_state_networks",
        ):
            unknown = [n for n in getattr(self, field_name) if n not in KNOWN_NETWORKS]
            if unknown:
                raise UsageError(
                    f"{field_name}: unknown network(s) {unknown}; choose from {list(KNOWN_NETWORKS)}"
                )
        if self.max_train_batches == 0:
            self.max_train_batches = None  # 0 on the command line: no cap
        self.periphery_channels = tuple(int(c) for c in self.periphery_channels)
        self.fovea_channels = tuple(int(c) for c in self.fovea_channels)
        self.networks = tuple(self.networks)
        self.proprio_networks = tuple(self.proprio_networks)
        self.aux_state_networks = tuple(self.aux_state_networks)
        self.fovea_position_networks = tuple(self.fovea_position_networks)
        self.gripper_state_networks = tuple(self.gripper_state_networks)
        no_fovea = [n for n in self.fovea_position_networks if n in (GAZE, FAST)]
        if no_fovea:
            raise UsageError(
                f"fovea_position_networks: {', '.join(no_fovea)} see(s) no fovea; choose from "
                f"{[n for n in ALL_NETWORKS if n not in (GAZE, FAST)]}"
            )
        if self.aux_state_weight < 0:
            raise UsageError(f"aux_state_weight must be >= 0, got {self.aux_state_weight}")

    def _check_model_options(self) -> None:
        for name in ("epochs", "batch_size", "fc_units", "mdn_components"):
            if getattr(self, name) < 1:
                raise UsageError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise UsageError(f"batch_size must be >= 2 (batch norm), got {self.batch_size}")
        if not self.learning_rate > 0:
            raise UsageError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.action_fc_layers < 1 or self.other_fc_layers < 1:
            raise UsageError("action_fc_layers and other_fc_layers must be >= 1")
        if self.action_l1_weight < 0 or self.action_l2_weight < 0:
            raise UsageError("action_l1_weight and action_l2_weight must be >= 0")
        if not 0 <= self.proprio_fourier_octaves <= 16:
            raise UsageError(
                f"proprio_fourier_octaves must be in [0, 16], got {self.proprio_fourier_octaves}"
            )

    def _check_training_options(self) -> None:
        if self.fovea_first_stride not in (1, 2):
            raise UsageError(f"fovea_first_stride must be 1 or 2, got {self.fovea_first_stride}")
        if self.early_stopping_patience < 0:
            raise UsageError(
                f"early_stopping_patience must be >= 0, got {self.early_stopping_patience}"
            )
        if self.action_normalisation not in ("per_network", "global"):
            raise UsageError(
                "action_normalisation must be 'per_network' or 'global', got "
                f"{self.action_normalisation!r}"
            )
        if self.fovea_jitter not in FOVEA_JITTER:
            raise UsageError(
                f"fovea_jitter must be one of {FOVEA_JITTER}, got {self.fovea_jitter!r}"
            )
        self._check_gripper_options()
        if self.gaze_decoding not in GAZE_DECODINGS:
            raise UsageError(
                f"gaze_decoding must be one of {GAZE_DECODINGS}, got {self.gaze_decoding!r}"
            )
        if self.lr_schedule not in LR_SCHEDULES:
            raise UsageError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.gaze_refinement_steps < 0 or self.gaze_refine_jitter_px < 0:
            raise UsageError(
                "gaze_refinement_steps and gaze_refine_jitter_px must be >= 0, got "
                f"{self.gaze_refinement_steps} and {self.gaze_refine_jitter_px}"
            )
        if self.gaze_refinement_steps and self.ablation in NO_REFINEMENT:
            raise UsageError(
                f"gaze_refinement_steps: ablation {self.ablation} has no gaze predictor on the "
                "full frames to refine; set gaze_refinement_steps=0"
            )
        if self.fovea_jitter_px < 0 or self.fovea_jitter_scale < 0:
            raise UsageError(
                "fovea_jitter_px and fovea_jitter_scale must be >= 0, got "
                f"{self.fovea_jitter_px} and {self.fovea_jitter_scale}"
            )

    def _check_gripper_options(self) -> None:
        if self.gripper_labels not in GRIPPER_LABELS:
            raise UsageError(
                f"gripper_labels must be one of {GRIPPER_LABELS}, got {self.gripper_labels!r}"
            )
        if not self.grasp_window_m > 0:
            raise UsageError(f"grasp_window_m must be > 0, got {self.grasp_window_m}")
        for name in ("gripper_positive_weight", "recovery_positive_weight"):
            if not getattr(self, name) > 0:
                raise UsageError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.gripper_offtarget_fraction < 1:
            raise UsageError(
                "gripper_offtarget_fraction must be in [0, 1), got "
                f"{self.gripper_offtarget_fraction}"
            )
        for name in ("gripper_threshold", "recovery_threshold"):
            t = getattr(self, name)
            if t is not None and not 0 < t < 1:
                raise UsageError(f"{name} must be in (0, 1) or None, got {t}")

    def uses_proprio(self, network: str) -> bool:
        """Whether ``network``'s head sees the end-effector pose."""
        return self.use_proprio or network in self.proprio_networks

    def uses_fovea_position(self, network: str) -> bool:
        """Whether ``network``'s head sees where its fovea was cut (``S.FOVEA_POSITION``)."""
        return network in self.fovea_position_networks

    def uses_gripper_state(self, network: str) -> bool:
        """Whether ``network``'s head sees the gripper command in force (``S.GRIPPER_STATE``)."""
        return network in self.gripper_state_networks

    def uses_aux_state(self, network: str) -> bool:
        """Whether ``network`` has the auxiliary state head (training only)."""
        return self.aux_state_weight > 0 and network in self.aux_state_networks

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UsageError(f"unknown config field(s) {unknown}")
        return cls(**d)

    @property
    def shard_variant(self) -> str:
        return SHARD_VARIANT.get(self.ablation, "dual")


PROFILES: dict[str, dict[str, Any]] = {
    # the paper's settings (appendix B)
    "paper": {},
    # the simulator pipeline on a 2-core CPU (one torch thread per run): at most 8 epochs of at
    # most 150 batches of 64 per network, stopped early on the validation loss, lr 1e-3
    "sim": {
        "epochs": 8,
        "batch_size": 64,
        "learning_rate": 1e-3,
        "max_train_batches": 150,
        "early_stopping_patience": 2,
        "metrics_max_samples": 2048,
    },
    # a shared 2-core CPU in ~10 minutes per ablation: 5 epochs of at most 25 batches of 32
    "small": {
        "epochs": 5,
        "batch_size": 32,
        "max_train_batches": 25,
        "max_val_batches": 10,
        "metrics_max_samples": 256,
    },
    # a few minutes on a 2-core CPU: same architecture, 3 epochs of at most 6 batches of 16
    "quick": {
        "epochs": 3,
        "batch_size": 16,
        "max_train_batches": 6,
        "max_val_batches": 4,
        "metrics_max_samples": 128,
    },
}


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["gripper_labels=grasp_window", "proprio_networks=slow,gripper"]`` -> typed values of
    TrainConfig fields (``--set`` on the command line): numbers, ``true``/``false``, ``none``
    for an optional field, comma-separated tuples."""
    fields = {f.name: str(f.type) for f in dataclasses.fields(TrainConfig)}
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep or name not in fields or name == "extra":
            known = ", ".join(n for n in fields if n != "extra")
            raise UsageError(f"--set {item!r}: expected FIELD=VALUE with FIELD one of: {known}")
        out[name] = _parse_value(name, fields[name], text.strip())
    return out


def _parse_value(name: str, kind: str, text: str) -> Any:
    """``text`` as the type ``kind`` (the field's annotation, as a string) of field ``name``."""
    if "None" in kind and text.lower() == "none":
        return None
    try:
        if kind.startswith("tuple"):
            item = int if "int" in kind else str
            return tuple(item(t) for t in text.split(",") if t)
        if kind.startswith("bool"):
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(text)
            return text.lower() in ("true", "1")
        if kind.startswith("int"):
            return int(text)
        if kind.startswith("float"):
            return float(text)
    except ValueError:
        wanted = kind.replace(" | None", " or none")
        raise UsageError(f"--set {name}={text}: not a valid {wanted}") from None
    return text


def make_config(profile: str = "paper", **overrides: Any) -> TrainConfig:
    """The config of a named profile, with fields overridden (None values are ignored)."""
    if profile not in PROFILES:
        raise UsageError(f"unknown profile {profile!r}; choose one of: {', '.join(PROFILES)}")
    values = {**PROFILES[profile], **{k: v for k, v in overrides.items() if v is not None}}
    return TrainConfig(**values)


@dataclass(frozen=True)
class NetSpec:
    """One network: what it sees, how deep its head is, what it outputs and how it learns.

    ``samples`` names the rows it trains on (see ``dualres.train.data.sample_mask``); ``target`` is the
    kind of output: "mdn", "action", "binary" (one logit), "steps" (a scaled regression) or
    "offset" (gaze_refine's offset from the crop's centre to the recorded gaze).
    """

    name: str
    input: str  # PERIPHERY, FOVEA, BOTH or FULL
    trunk: str  # "spatial_softmax" (peripheral trunk) or "conv_blocks" (foveated trunk)
    fc_layers: int  # FC layers, including the output layer
    target: str  # "mdn", "action", "binary", "steps" or "offset"
    samples: str  # row selection, see dualres.train.data.sample_mask


def network_specs(config: TrainConfig) -> dict[str, NetSpec]:
    """The networks an ablation trains, keyed by name (Algorithm 1's parameters)."""
    a, o = config.action_fc_layers, config.other_fc_layers
    rec_rows = "recovery_slow" if config.recovery_policy_steps == "slow" else "recovery_all"
    specs = {
        GAZE: NetSpec(GAZE, PERIPHERY, "spatial_softmax", o, "mdn", "all"),
        FAST: NetSpec(FAST, PERIPHERY, "spatial_softmax", a, "action", "fast"),
        SLOW: NetSpec(SLOW, FOVEA, "conv_blocks", a, "action", "slow_standard"),
        RECOVERY: NetSpec(RECOVERY, FOVEA, "conv_blocks", a, "action", rec_rows),
        GRIPPER: NetSpec(GRIPPER, FOVEA, "conv_blocks", a, "binary", "not_failure"),
        RECOVERY_CLASSIFIER: NetSpec(RECOVERY_CLASSIFIER, FOVEA, "conv_blocks", o, "binary", "all"),
        RECOVERY_STEPS: NetSpec(RECOVERY_STEPS, FOVEA, "conv_blocks", o, "steps", "failure"),
        SPEED_CLASSIFIER: NetSpec(
            SPEED_CLASSIFIER, FOVEA, "conv_blocks", o, "binary", "not_failure"
        ),
    }
    if config.ablation == "privileged_state":  # rung R2: no images, so no gaze network
        del specs[GAZE]
        specs = {
            k: dataclasses.replace(v, input=STATE, trunk="state_mlp") for k, v in specs.items()
        }
    else:
        _apply_ablation(specs, config.ablation)
    if config.gaze_refinement_steps > 0 and GAZE in specs:  # a departure: gaze_refine.py
        specs[GAZE_REFINE] = NetSpec(GAZE_REFINE, FOVEA, "conv_blocks", a, "offset", "all")
    if config.networks:
        specs = {k: v for k, v in specs.items() if k in config.networks}
    return specs


def _apply_ablation(specs: dict[str, NetSpec], ab: str) -> None:
    """Turn the proposed method's ``specs`` into those of ablation ``ab``, in place."""

    def swap(name: str, **changes: Any) -> None:
        specs[name] = dataclasses.replace(specs[name], **changes)

    if ab in ("no_gaze_128x72", "no_gaze_1280x720"):
        source = PERIPHERY if ab == "no_gaze_128x72" else FULL
        del specs[GAZE]
        for name in list(specs):
            swap(name, input=source)
    elif ab == "no_action_separation":
        # "both the fast-action and slow-action were trained using only the peripheral image":
        # one peripheral action network for every standard step, no speed classifier
        del specs[FAST], specs[SPEED_CLASSIFIER]
        swap(SLOW, input=PERIPHERY, trunk="spatial_softmax", samples="standard")
    elif ab == "fast_from_fovea":
        swap(FAST, input=FOVEA, trunk="conv_blocks")
    elif ab == "fast_from_fovea_periphery":
        swap(FAST, input=BOTH, trunk="both")
    elif ab == "slow_from_fovea_periphery":
        swap(SLOW, input=BOTH, trunk="both")
    elif ab == "one_network_standard_recovery":
        del specs[RECOVERY], specs[RECOVERY_CLASSIFIER], specs[RECOVERY_STEPS]
        swap(SLOW, samples="slow_standard_and_recovery")
    elif ab == "no_recovery_step_predictor":
        del specs[RECOVERY_STEPS]
