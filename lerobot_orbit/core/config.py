"""The orbit group: which views a model trains on, in which mode, and how strong Eq. (repair) is.

One dataclass for every world model the project trains: `orbit_wm` nests it as `--policy.orbit.*`,
LeRobot's TD-MPC reads it from the `--orbit.*` flags of the train CLIs (and saves it beside its
checkpoint), and `lerobot_orbit.integration` validates a command line with it before any work.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field

from lerobot_orbit.core.views import NOTATIONS, VIEWS, check_view_names
from lerobot_orbit.envs import ENV_ADAPTERS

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


REL_ANCHORS: tuple[str, ...] = ("start", "step")
DISAGREEMENTS: tuple[str, ...] = ("auto", "cosine", "sq", "effect")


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
    # Which state `rel` is written against. start: every action of a horizon against the state
    # at its start (the paper's; the only one orbit_wm reads). step: each action against the
    # state at its own step (TD-MPC only: its latent rollout reads one action per step).
    rel_anchor: str = "start"
    # Task loss: infonce (latent targets) or mse.
    task: str = "infonce"
    temperature: float = TEMPERATURE
    # Trained teacher checkpoint, needed by mode `orbit_mean`.
    teacher_path: str | None = None
    # How the views' disagreement d is measured. auto: 1 - cos for infonce, squared distance
    # for mse and for TD-MPC (the units of its consistency loss); cosine; sq; effect (TD-MPC
    # only): the squared distance as a fraction of the action effect, how far the abs rollout
    # moves when the window's commands are swapped for another window's. Ignoring the actions
    # then no longer pays. It is scale-free, so it wants a lambda near 0.01, not 16.
    disagreement: str = "auto"
    # TD-MPC only: an environment adapter with a simulator replay (pusht). Each batch's swapped
    # commands are replayed from the window's first frame and their rollout is trained with
    # TD-MPC's consistency loss (counterfactual supervision). Needs the simulator while training.
    counterfactual: str | None = None
    # Weight of that supervision against the data's own consistency loss (both also scaled by
    # TD-MPC's consistency_coeff; 1: a swapped window counts as much as a recorded one). A larger
    # weight makes ignoring the actions dearer against a squared-error disagreement at a large
    # lambda (16 with --orbit.lambda=16, README).
    counterfactual_weight: float = 1.0

    def validate(self) -> None:
        check_view_names(self.views, flag="--orbit.views")
        check_view_names([self.stored], flag="--orbit.stored")
        check_mode(self.mode, self.views, self.canonical, self.lambda_)
        if self.task not in TASKS:
            raise ValueError(f"Unknown --orbit.task={self.task!r}; expected one of {list(TASKS)}.")
        if self.mode == "orbit_mean" and not self.teacher_path:
            raise ValueError("--orbit.mode=orbit_mean needs --orbit.teacher_path=<teacher checkpoint>.")
        if self.rel_anchor not in REL_ANCHORS:
            raise ValueError(
                f"Unknown --orbit.rel_anchor={self.rel_anchor!r}; expected one of {list(REL_ANCHORS)}."
            )
        if self.temperature <= 0:
            raise ValueError(f"--orbit.temperature must be > 0, got {self.temperature=}.")
        if self.disagreement not in DISAGREEMENTS:
            raise ValueError(
                f"Unknown --orbit.disagreement={self.disagreement!r}; expected one of {list(DISAGREEMENTS)}."
            )
        if self.counterfactual_weight < 0:
            raise ValueError(f"--orbit.counterfactual_weight must be >= 0, got {self.counterfactual_weight}.")
        if self.counterfactual is None and self.counterfactual_weight != 1.0:
            raise ValueError(
                "--orbit.counterfactual_weight weights the counterfactual supervision; set "
                "--orbit.counterfactual=pusht as well, or drop the weight."
            )
        if self.counterfactual is not None:
            adapter = ENV_ADAPTERS.get(self.counterfactual)
            if adapter is None or adapter.replay is None:
                with_replay = sorted(k for k, a in ENV_ADAPTERS.items() if a.replay is not None)
                raise ValueError(
                    f"--orbit.counterfactual={self.counterfactual!r} needs an environment adapter with a "
                    f"simulator replay; these have one: {with_replay}."
                )
