"""Per-task configs (`get_config(task, quick)`), flax-examples style: one frozen, nested record.
About 440 lines because every setting, its flag, its help text and its check live here once.

`RunConfig` holds every setting of `python -m experiments.run TASK`, each under one name in one
sub-config, with one default: `data`, `align`, `gan`, `sim`, `adapt` (the library's own
`cia_jax.adapt.config.AdaptConfig`) and `hardware` (which robot adapter executes, where it is,
how its camera is calibrated). `to_dict` / `from_dict` are its JSON form (the workdir's
`config.json`, `results.json`'s "config"); `from_dict` accepts exactly the fields of this
version and refuses anything else, the old flat form included, with a one-line `ConfigError`.
Nothing here imports JAX: the CLI builds and checks the config before any slow import.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import typing
from pathlib import Path

from cia_jax.adapt.config import REWARDS, AdaptConfig

HARDWARE = ("sim", "realman", "dry-run")
ROLLOUTS = ("auto", "mjx", "c")
TOGETHER = ("auto", "on", "off")
VIDEO_TRIALS = 3  # trials whose policy executions `experiments.run` renders by default
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "width", "height")
ROTATIONS = ("axis_angle", "6d")
FRAME_RATES = ("native", "robot", "human")


class ConfigError(ValueError):
    """A config (stored or from flags) that this version cannot use (one-line message)."""


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """Preprocessing: the human demonstrations."""

    videos: int = 96  # synthetic human demonstrations generated when --data is not given


@dataclasses.dataclass(frozen=True)
class AlignConfig:
    """Contrast: the IAAformer."""

    # 600 steps: the reward ranks executions by success (within-trial ROC AUC 0.77 default
    # model, 0.93 quick model; 60 steps: 0.30, i.e. worse than chance; see README, "Adapt").
    train_steps: int = 600
    # how the wrist / tcp rotation is fed (`IAAConfig.rotation`): "axis_angle" or "6d"
    rotation: str = "axis_angle"
    # the clock both embodiments are embedded on: "native" (human videos at their fps, robot
    # executions at one row per plan step), "robot" (human videos resampled to the robot's
    # row rate before the IAAformer is trained and the reward embeds them) or "human" (robot
    # executions resampled to the human fps before the reward embeds them; the IAAformer
    # trains on the human videos as they are)
    frame_rate: str = "human"
    # probability that a hindsight object negative is the video's own object stream stalled
    # part way (`HindsightConfig.p_stall`) rather than another video's first object frame;
    # 0 is the paper's augmentation
    stall: float = 0.5

    def __post_init__(self):
        if self.rotation not in ROTATIONS:
            raise ConfigError(f"align.rotation '{self.rotation}'; valid: {', '.join(ROTATIONS)}")
        if self.frame_rate not in FRAME_RATES:
            raise ConfigError(
                f"align.frame_rate '{self.frame_rate}'; valid: {', '.join(FRAME_RATES)}"
            )
        if not 0.0 <= self.stall <= 1.0:
            raise ConfigError(f"align.stall {self.stall}: a probability in [0, 1]")


@dataclasses.dataclass(frozen=True)
class GANConfig:
    """Imitate: TrajGAN and its semantic directions."""

    train_steps: int = 3000
    traj_steps: int = 64  # rows of a generated trajectory
    directions: int = 6  # K semantic directions


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """The simulator the candidates are rolled out in."""

    substeps: int = 20  # physics steps (4 ms) per trajectory step: 64 steps = 5.1 s
    # where TS-CEM rolls its candidates out: "mjx" (batched), "c" (MuJoCo C one by one) or
    # "auto" (MJX on a GPU, MuJoCo C on a CPU, where it is ~20x faster)
    rollouts: str = "auto"
    # "on": every trial advances together, their populations rolled out in one batch and
    # their executions sent to the simulated robot in one batch (same records as "off", the
    # trials one after another); "auto": on with an accelerator and the simulated robot. A
    # real arm always runs the trials one after another.
    trials_together: str = "auto"

    def __post_init__(self):
        if self.rollouts not in ROLLOUTS:
            raise ConfigError(f"sim.rollouts '{self.rollouts}'; valid: {', '.join(ROLLOUTS)}")
        if self.trials_together not in TOGETHER:
            raise ConfigError(
                f"sim.trials_together '{self.trials_together}'; valid: {', '.join(TOGETHER)}"
            )


@dataclasses.dataclass(frozen=True)
class HardwareConfig:
    """The robot adapter of the elite executions."""

    kind: str = "sim"  # "sim" (simulated robot), "realman" (the RM65), "dry-run" (its sim mode)
    ip: str = "192.168.1.18"  # the Realman controller's address
    port: int = 8080
    # The real arm's recording camera, calibrated (`--camera FILE.json`): eye (3, metres,
    # anchor frame), world-to-camera rotation rows (9; x right, y down, z forward), fx, fy,
    # cx, cy (pixels), width, height (pixels). Empty: the scene's nominal recording camera.
    camera: tuple = ()

    def __post_init__(self):
        if self.kind not in HARDWARE:
            raise ConfigError(f"hardware.kind '{self.kind}'; valid: {', '.join(HARDWARE)}")
        if len(self.camera) not in (0, 18):
            raise ConfigError(f"hardware.camera: 18 numbers or none, got {len(self.camera)}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Everything `python -m experiments.run TASK` does, in one frozen record (saved as JSON)."""

    task: str
    seed: int = 0  # the root of every random stream (`cia_jax.seeds`)
    quick: bool = False
    trials: int = 30  # evaluation trials (novel layouts)
    data: DataConfig = DataConfig()
    align: AlignConfig = AlignConfig()
    gan: GANConfig = GANConfig()
    sim: SimConfig = SimConfig()
    adapt: AdaptConfig = AdaptConfig()
    hardware: HardwareConfig = HardwareConfig()


def get_config(task: str, quick: bool = False) -> RunConfig:
    """The default config of `task`; `quick=True` shrinks every stage to run in minutes."""
    from cia_jax.tasks import check_task  # the registry imports JAX: only once a task is read

    return _config(check_task(task), quick)


def _config(task: str, quick: bool) -> RunConfig:
    """`get_config` without the task check (the flag help texts read the defaults)."""
    cfg = RunConfig(task=task)
    if not quick:
        return cfg
    adapt = dataclasses.replace(cfg.adapt, population=32, executions=6, elites=3)
    return dataclasses.replace(
        cfg,
        quick=True,
        trials=4,
        data=DataConfig(videos=32),
        align=dataclasses.replace(cfg.align, train_steps=300),
        gan=dataclasses.replace(cfg.gan, train_steps=1200),
        adapt=adapt,
    )


def replace(cfg, **changes):
    """`cfg` with dotted fields replaced: `replace(cfg, **{"adapt.population": 8, "trials": 1})`."""
    nested: dict[str, dict] = {}
    flat = {}
    for name, value in changes.items():
        head, _, rest = name.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            flat[name] = value
    for head, sub in nested.items():
        flat[head] = replace(getattr(cfg, head), **sub)
    return dataclasses.replace(cfg, **flat)


def to_dict(cfg: RunConfig) -> dict:
    """The JSON form of `cfg` (nested dicts; `from_dict` reads it back to an equal config)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def from_dict(d, where: str = "config", cls=RunConfig):
    """The config a `to_dict` wrote; `ConfigError` naming `where` and the field otherwise.

    Every field of this version must be present, and nothing else: a stored config of the old
    flat form (`cem_population`, `n_videos`, ... at the top) is refused, not repaired.
    """
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected an object of {cls.__name__} fields, got {d!r:.60}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for k in d:
        if k not in names:
            raise ConfigError(
                f"{where}: field '{k}' is not a field of {cls.__name__} (a config of the old flat "
                f"form, or of another version); start a fresh --workdir or use --force-new"
            )
    kwargs = {}
    for name in names:
        if name not in d:
            raise ConfigError(f"{where}: field '{name}' of {cls.__name__} is missing")
        hint, value = hints[name], d[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = from_dict(value, f"{where}: {name}", hint)
        elif hint is tuple and isinstance(value, list):
            kwargs[name] = tuple(value)
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"{where}: {e}") from None


def load_camera(path: Path) -> tuple:
    """The 18 numbers of `HardwareConfig.camera` from a calibration JSON file (`--camera`):
    eye [3] (m, robot origin frame), world_to_cam [3][3], fx, fy, cx, cy, width, height (px)."""
    try:
        c = json.loads(Path(path).read_text())
        rot = [x for row in c["world_to_cam"] for x in row]
        if len(c["eye"]) != 3 or len(rot) != 9:
            raise ValueError("eye must have 3 numbers and world_to_cam 3 x 3")
        return tuple(float(x) for x in (*c["eye"], *rot, *(c[k] for k in CAMERA_KEYS)))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"--camera {path}: {type(e).__name__}: {e}") from None


STAGES = ("priors", "learn", "adapt")


class _Parser(argparse.ArgumentParser):
    """Lists the registered tasks in `--help` only: parsing the flags imports no JAX, so that a
    held workdir is refused at once (`experiments.run.main`)."""

    task_action: argparse.Action | None = None

    def format_help(self) -> str:
        from cia_jax.tasks import TASKS

        if self.task_action is not None:
            self.task_action.help = f"task to learn, one of: {', '.join(TASKS)}"
        return super().format_help()


def parser(
    prog: str = "python -m experiments.run", description: str = ""
) -> argparse.ArgumentParser:
    """The flags of `experiments.run`: a config (`from_flags`) and how to run it."""
    d = RunConfig(task="grasp")
    ap = _Parser(prog=prog, description=description)
    add = ap.add_argument
    ap.task_action = add("task", help="task to learn (a name of cia_jax.tasks.TASKS)")
    add(
        "--workdir",
        type=Path,
        default=None,
        help="where checkpoints, logs and results go (default runs/TASK)",
    )
    add(
        "--seed",
        type=int,
        default=None,
        help=f"root seed of every random stream (default {d.seed})",
    )
    add("--quick", action="store_true", help="a tiny config that runs end to end in minutes")
    add(
        "--data",
        type=Path,
        default=None,
        help="folder of priors .npz files to use instead of generated demonstrations",
    )
    add(
        "--hardware",
        choices=HARDWARE,
        default=None,
        help=f"hardware.kind: robot adapter of the elite executions (default {d.hardware.kind}: the simulated robot)",
    )
    add(
        "--robot-ip",
        default=None,
        help=f"hardware.ip: Realman controller address (default {d.hardware.ip})",
    )
    add(
        "--robot-port",
        type=int,
        default=None,
        help=f"hardware.port: Realman controller port (default {d.hardware.port})",
    )
    add(
        "--camera",
        type=Path,
        default=None,
        help="hardware.camera: JSON calibration of the real arm's recording camera: eye [3] (m, robot "
        "origin frame), world_to_cam [3][3] (rows x right, y down, z forward), fx, fy, cx, cy, width, "
        "height (px)",
    )
    add(
        "--reward",
        choices=REWARDS,
        default=None,
        help="adapt.reward: alignment reward's distance, outcome (default; robot->human and "
        "human->robot over the last quarter of each video, each matched in the whole other video), "
        "two_sided (both ways over the whole videos) or one_sided (the paper's Eq. reward)",
    )
    add(
        "--rotation",
        choices=ROTATIONS,
        default=None,
        help=f"align.rotation: the IAAformer's rotation input (default {d.align.rotation})",
    )
    add(
        "--frame-rate",
        choices=FRAME_RATES,
        default=None,
        help=f"align.frame_rate (default {d.align.frame_rate}): native (each embodiment at its own "
        "rate), robot (the human videos resampled to the robot's row rate) or human (the robot's "
        "executions resampled to the human fps before the reward)",
    )
    add(
        "--stall",
        type=float,
        default=None,
        help=f"align.stall: probability that a hindsight object negative of the IAAformer is the "
        f"video's own object stream stalled part way (default {d.align.stall}; 0: the paper's "
        "augmentation, another video's first object frame)",
    )
    add(
        "--trials",
        type=int,
        default=None,
        help=f"trials: evaluation trials (default {d.trials}; --quick {_config('grasp', True).trials})",
    )
    add(
        "--population",
        type=int,
        default=None,
        help=f"adapt.population: TS-CEM candidates rolled out per iteration (default {d.adapt.population}; "
        f"use 1024 on a GPU)",
    )
    add(
        "--rollouts",
        choices=ROLLOUTS,
        default=None,
        help="sim.rollouts: where TS-CEM rolls its candidates out: batched MJX, or MuJoCo C one by one "
        "(default auto: MJX on a GPU, MuJoCo C on a CPU, where it is ~20x faster)",
    )
    add(
        "--trials-together",
        choices=TOGETHER,
        default=None,
        help="sim.trials_together: advance every trial together, rolling out all populations "
        "and executions in shared batches (same records as one after another; default auto: "
        "on with an accelerator and the simulated robot)",
    )
    add(
        "--force-new",
        action="store_true",
        help="the workdir holds a run of another config: move it aside (WORKDIR.old-TIMESTAMP) and start "
        "afresh (without it such a workdir is refused)",
    )
    add(
        "--videos",
        default=str(VIDEO_TRIALS),
        help=f"render the policy executions of the first N trials as videos (WORKDIR/videos/*.mp4; "
        f"default {VIDEO_TRIALS}: about 2 s a video on a laptop CPU, three a trial), or 'all'",
    )
    add(
        "--no-video",
        action="store_true",
        help="no execution videos (--videos 0; the report still is written)",
    )
    add(
        "--stages",
        default="all",
        help=f"comma list of stages to run: {','.join(STAGES)} (default all)",
    )
    return ap


def from_flags(args: argparse.Namespace) -> RunConfig:
    """The config the flags of `parser` name: `get_config(task, quick)` with every flag given
    applied; `ConfigError` (one line, naming the flag) for a bad value."""
    from cia_jax.tasks import TASKS

    if args.task not in TASKS:
        raise ConfigError(f"unknown task '{args.task}'; valid tasks: {', '.join(TASKS)}")
    cfg = get_config(args.task, args.quick)
    if args.trials is not None and args.trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {args.trials}")
    if args.population is not None and args.population < cfg.adapt.executions:
        raise ConfigError(
            f"--population must be >= {cfg.adapt.executions} (the executions per iteration), "
            f"got {args.population}"
        )
    flags = {
        "seed": args.seed,
        "trials": args.trials,
        "adapt.population": args.population,
        "adapt.reward": args.reward,
        "align.rotation": args.rotation,
        "align.frame_rate": args.frame_rate,
        "align.stall": args.stall,
        "sim.rollouts": args.rollouts,
        "sim.trials_together": args.trials_together,
        "hardware.kind": args.hardware,
        "hardware.ip": args.robot_ip,
        "hardware.port": args.robot_port,
        "hardware.camera": None if args.camera is None else load_camera(args.camera),
    }
    return replace(cfg, **{k: v for k, v in flags.items() if v is not None})


def parse_videos(args: argparse.Namespace) -> int | None:
    """`--videos` / `--no-video`: how many trials' policy executions to render (None: all)."""
    if args.no_video:
        return 0
    if args.videos == "all":
        return None
    try:
        n = int(args.videos)
    except ValueError:
        n = -1
    if n < 0:
        raise ConfigError(f"--videos must be a count >= 0 or 'all', got {args.videos!r}")
    return n


def parse_stages(text: str) -> set:
    """`--stages`: "all" or a comma list of `STAGES`."""
    stages = set(STAGES) if text == "all" else {s.strip() for s in text.split(",")}
    bad = stages - set(STAGES)
    if bad:
        raise ConfigError(f"--stages: unknown stage(s) {sorted(bad)}; valid: {', '.join(STAGES)}")
    return stages


__all__ = [
    "RunConfig",
    "DataConfig",
    "AlignConfig",
    "GANConfig",
    "SimConfig",
    "HardwareConfig",
    "AdaptConfig",
    "ConfigError",
    "get_config",
    "replace",
    "to_dict",
    "from_dict",
    "load_camera",
    "parser",
    "from_flags",
    "parse_stages",
    "STAGES",
    "REWARDS",
    "HARDWARE",
    "ROLLOUTS",
]
