"""The orbit group: which views a model trains on, in which mode, and how strong Eq. (repair) is.

One dataclass for every world model the project trains: `orbit_wm` nests it as `--policy.orbit.*`,
and `lerobot_orbit.integration` validates a command line with it before any work. LeRobot's TD-MPC
reads the same group plus its own fields (`TDMPCOrbitConfig` in `lerobot_orbit.models.tdmpc`) from
the `--orbit.*` flags of the train CLIs, and saves it beside its checkpoint.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field

from lerobot_orbit.core.views import NOTATIONS, VIEWS, check_view_names

MODES: tuple[str, ...] = ("teacher", "pooled", "repaired", "orbit_mean")
TASKS: tuple[str, ...] = ("infonce", "mse")
# InfoNCE temperature, the paper's; the default of --orbit.temperature and --train.temperature.
TEMPERATURE = 0.1
# The paper's operating point for lambda in Eq. (repair); the default of every lambda flag.
PAPER_LAMBDA = 16.0


def check_mode(mode: str, views: Sequence[str], canonical: str, lambda_: float) -> None:
    """Validate the orbit settings with messages naming the offending flag."""
    if mode not in MODES:
        raise ValueError(f"Unknown --orbit.mode={mode!r}; expected one of {list(MODES)}.")
    check_view_names(list(views), flag="--orbit.views")
    lossy = [v for v in views if NOTATIONS[v].lossy]
    if lossy:
        raise ValueError(
            f"--orbit.views has lossy notation(s) {lossy}: they are not relabellings of the window "
            "(the certificate rejects them) and cannot be executed; train on invertible ones."
        )
    if canonical not in views:
        raise ValueError(f"--orbit.canonical={canonical!r} must be one of --orbit.views={list(views)}.")
    if mode != "teacher" and len(views) < 2:
        raise ValueError(f"mode {mode!r} needs at least two --orbit.views, got {list(views)}.")
    if not isinstance(lambda_, (int, float)) or lambda_ != lambda_ or lambda_ < 0:
        raise ValueError(f"--orbit.lambda must be a number >= 0, got {lambda_!r}.")
    if mode == "repaired" and lambda_ == 0:
        raise ValueError("--orbit.mode=repaired needs --orbit.lambda > 0 (use --orbit.mode=pooled for 0).")


DISAGREEMENTS: tuple[str, ...] = ("auto", "cosine", "sq")


@dataclass
class OrbitConfig:
    """The orbit group: which views, which training mode, how strong the consistency term.

    On the command line `--orbit.lambda=16` (lerobot-orbit-train) or `--policy.orbit.lambda_=16`
    (stock lerobot-train): `lambda` is a Python keyword, so the field is `lambda_`.
    """

    # Disagreement weight of Eq. (repair); 16 is the paper's operating point.
    lambda_: float = PAPER_LAMBDA
    # Views the model is trained and audited on; K >= 2 for every mode but `teacher`.
    views: list[str] = field(default_factory=lambda: list(VIEWS))
    # The teacher's view, and the view reported as "canonical".
    canonical: str = "abs"
    # teacher | pooled | repaired | orbit_mean.
    mode: str = "repaired"
    # How the dataset writes `action`: "abs" (targets) or "rel" (deltas from the state).
    stored: str = "abs"
    # Action dimensions that stay absolute in every view (a gripper, say).
    exclude_dims: list[int] = field(default_factory=list)
    # State index for each action dimension when the widths or orders differ.
    action_to_state: list[int] | None = None
    # Task loss: infonce (latent targets) or mse.
    task: str = "infonce"
    temperature: float = TEMPERATURE
    # Trained teacher checkpoint, needed by mode `orbit_mean`.
    teacher_path: str | None = None
    # How the views' disagreement d is measured. auto: 1 - cos for infonce, squared distance
    # for mse and for TD-MPC (the units of its consistency loss); cosine; sq.
    disagreement: str = "auto"

    def validate(self) -> None:
        check_view_names(self.views, flag="--orbit.views")
        check_view_names([self.stored], flag="--orbit.stored")
        check_mode(self.mode, self.views, self.canonical, self.lambda_)
        if self.task not in TASKS:
            raise ValueError(f"Unknown --orbit.task={self.task!r}; expected one of {list(TASKS)}.")
        if self.mode == "orbit_mean" and not self.teacher_path:
            raise ValueError("--orbit.mode=orbit_mean needs --orbit.teacher_path=<teacher checkpoint>.")
        if self.temperature <= 0:
            raise ValueError(f"--orbit.temperature must be > 0, got {self.temperature=}.")
        if self.disagreement not in DISAGREEMENTS:
            raise ValueError(
                f"Unknown --orbit.disagreement={self.disagreement!r}; expected one of {list(DISAGREEMENTS)}."
            )
