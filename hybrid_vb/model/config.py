"""Typed configs of the network and of its training; saved (as plain dicts) in checkpoints."""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field, fields, is_dataclass


@dataclass
class ModelConfig:
    """ViewBirdiformer / TransMotion architecture (paper, "Implementation Details")."""

    kind: str = "viewbirdiformer"  # or "transmotion" (on-ground-only motion baseline)
    d_model: int = 32  # embedding dimension d (paper: 32)
    mlp_hidden: int = 16  # hidden units of the input-embedding MLPs (paper: 16)
    n_heads: int = 8  # heads of every multi-head attention (paper: 8)
    ffn_hidden: int = 64  # feed-forward width after each attention
    dropout: float = 0.0  # the model is tiny; regularised by state perturbation instead
    rel_transform: bool = True  # paper's relative position transformation (ablation: False)
    ego_hint: bool = True  # differentiable least-squares ego-motion from the boxes as base
    residual_heads: bool = True  # heads predict corrections to geometric / motion bases
    # with rel_transform False (whose t - 1 state is in world coordinates), the bases of a
    # track only in the state and of every velocity are 0, not the world-frame p + v and v
    # the heads' camera-frame outputs were added to before; a saved config without this field
    # and with rel_transform False (the shipped abl_norel_*.pt) loads as False (from_dict)
    norel_zero_base: bool = True
    position_scale: float = 10.0  # metres per unit of the position inputs
    keep_frames: int = 5  # a track unseen for this many frames leaves the state
    # inference only: each prediction averaged with that of the mirrored frame, mirrored back
    # (model/mirror.py; load_checkpoint wraps the network); training is unchanged
    mirror_average: bool = False

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        """The config a saved :meth:`to_dict` holds; a field it lacks takes its default, except
        ``norel_zero_base``: False where ``rel_transform`` is False (a network trained before
        the field existed, with the world-frame bases, keeps them)."""
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "norel_zero_base" not in kw and kw.get("rel_transform", True) is False:
            kw["norel_zero_base"] = False
        return cls(**kw)

    def to_dict(self) -> dict:
        return asdict(self)

    def architecture(self) -> dict:
        """:meth:`to_dict` without the inference-only settings (``mirror_average``): two
        configs with the same architecture hold interchangeable weights."""
        d = self.to_dict()
        d.pop("mirror_average")
        return d


@dataclass
class TrainConfig:
    """Training of one model (``python -m hybrid_vb.train``)."""

    scene: str = "hotel"  # intra: the scene; cross: the test scene
    split: str = "intra"
    condition: str = "noisy"
    seed: int = 0
    lr: float = 1e-3  # Adam, constant (paper)
    batch_frames: int = 128
    max_minutes: float = 10.0  # wall-clock budget (the issue allows 20)
    max_steps: int = 6000
    eval_every: int = 500  # validation and checkpoint choice every this many steps
    lambda_ego: float = 1.0  # lambda1 (paper: 1.0)
    lambda_proj: float = 0.3  # lambda2 (paper: 0.3 after the warm-up)
    proj_warmup: float = 0.3  # share of the steps before lambda2 switches on (curriculum)
    lambda_nll: float = 0.05  # Gaussian NLL of the variance heads (residuals detached)
    ego_yaw_weight: float = 5.0  # metres per radian in the ego-motion loss
    perturb_prob: float = 0.7  # share of frames whose t-1 state is perturbed
    perturb_pos: float = 0.25  # m, std of the state position perturbation (scaled per frame)
    perturb_vel: float = 0.08  # m per step
    perturb_ego: float = 0.06  # m and rad, of the previous ego-motion
    perturb_common: float = 0.1  # m per step, a velocity shared by camera and crowd
    rollout_mix: float = 0.0  # after the warm-up, share of batches on the model's own rollouts
    rollout_refresh: int = 500  # steps between regenerating rollout states
    smooth_states: bool = False  # Kalman-smoothed image states
    reproj_loss: bool = True  # ablation "w/o ReprojectionLoss": False
    threads: int = 1
    # training on the model's own rollouts (hybrid_vb.model.bptt); 0 frames = off
    bptt_frames: int = 0  # K: frames each window is rolled through with gradients
    bptt_batch: int = 16  # windows per step (beside the teacher-forced batch)
    bptt_weight: float = 1.0  # weight of the window loss (camera + pedestrians, metres)
    bptt_ped_weight: float = 1.0  # weight of its pedestrian term relative to the camera's
    bptt_refresh: int = 100  # steps between re-rolling the sequences windows start from
    bptt_sequences: int = 160  # sequences re-rolled at each refresh (windows come from them)
    cameras: int = 0  # render train / val with this many random cameras (0: the default one)
    camera_seed: int = 1000  # their draw (data.render.random_cameras)
    # checkpoint choice: "score" (os_dx + 5 os_dr + os_dt + 0.1 (ro_dx + ro_dt)) or "rollout"
    # (ro_dx + ro_dt); train_steps.validation_metrics
    select: str = "score"
    init: str = ""  # checkpoint whose weights training starts from ("" : random init)
    # exponential moving average of the weights, decay per step (0: off); validation and the
    # checkpoint then use the averaged weights, training goes on with the live ones
    ema: float = 0.0
    model: ModelConfig = field(default_factory=ModelConfig)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names and k != "model"}
        return cls(model=ModelConfig.from_dict(d.get("model", {})), **kw)


def unknown_fields(d: dict) -> list[str]:
    """The keys of a saved :meth:`TrainConfig.to_dict` (its ``model`` too, as ``model.KEY``)
    that :meth:`TrainConfig.from_dict` drops: written by a newer or another version."""
    names = {f.name for f in fields(TrainConfig)}
    out = [str(k) for k in d if k not in names]
    model = d.get("model", {})
    if isinstance(model, dict):
        m_names = {f.name for f in fields(ModelConfig)}
        out += [f"model.{k}" for k in model if k not in m_names]
    return out


def missing_fields(d: dict) -> list[str]:
    """The fields of :class:`TrainConfig` a saved config lacks (``from_dict`` defaults them;
    an older checkpoint's expected)."""
    return [f.name for f in fields(TrainConfig) if f.name not in d]


def range_problems(cfg: ModelConfig) -> list[str]:
    """``model.name=value (must be ...)`` for each field of a :class:`ModelConfig` of the right
    type but out of its range (a network with them builds and loads but cannot predict)."""
    import math

    out = []
    if not (math.isfinite(cfg.position_scale) and cfg.position_scale > 0):
        out.append(f"model.position_scale={cfg.position_scale!r} (must be a finite number > 0)")
    if cfg.keep_frames < 1:
        out.append(f"model.keep_frames={cfg.keep_frames!r} (must be >= 1)")
    if not 0 <= cfg.dropout < 1:
        out.append(f"model.dropout={cfg.dropout!r} (must be >= 0 and < 1)")
    return out


def type_problems(cfg) -> list[str]:
    """``name=value (not TYPE)`` for each field of a config dataclass (nested ones as
    ``model.name``) whose value is not of its default's type (an int field takes no float,
    nor a bool; a float field takes an int): what a damaged checkpoint's config holds."""
    out = []
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if f.default is MISSING:  # the nested ModelConfig
            if is_dataclass(v):
                out += [f"{f.name}.{p}" for p in type_problems(v)]
            else:
                out.append(f"{f.name}={v!r:.40} (not a dict)")
            continue
        want = type(f.default)
        if want is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
        elif want is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        else:
            ok = isinstance(v, want)
        if not ok:
            out.append(f"{f.name}={v!r:.40} (not {want.__name__})")
    return out
