"""`make study`: the paper's study as one plan that resumes partition by partition (docs/study.md).

The study is every cell of Tables IV and V (the simulation benchmark: the registry's benchmark tasks x the
``sim`` plan's policies at training seed 1, primary and held-out rollouts) and of Table VI (the
report's control policies x its training seeds on ``CONTROL_TASKS``, primary rollouts). A cell is
one (task, policy, training seed, split); a step is one ``<task>/policy`` partition with the rollout
assets of its cells, so a cell that two tables share is one rollout, run once.

Order: the steps of training seed 1 (every Table IV and V cell and seed 1 of every Table VI column)
form the first rollout stage, those of seed 2 the next, seed 3 the last, so that seed 1 of every
column has finished before seeds 2 and 3 start; within a stage the cheapest step comes first (the
estimate of ``study_estimate`` at the measured rates). The plan starts with the data stages of the
tasks it trains on and ends with the reports of its tables.

The object-blind reference (``assets.blind``, not trained) gets one cheap step per task the plan evaluates, its
held-out split too where the task has held-out cells, after the training stages and before the reports
(``blind_stage``); resume
leaves out a split whose reference summary is stored (``stored_runs.blind_store_status``).

Resume: a cell whose summary the store already holds for the current design and settings
(``stored_runs``) is left out of its step, and a step with no cell left is skipped; the data stages
keep only the tasks with a step left. ``--only`` (``TACIT_STUDY_PARTS``) selects parts: ``table4``,
``table5``, ``table6-seed1``, ``table6-seed2``, ``table6-seed3``, ``reports``; ``sim`` = table4 and
table5, ``table6`` = its three seeds, ``all`` = everything. ``--tasks`` (``TACIT_STUDY_TASKS``) keeps the cells of
some tasks only (``peg_grid``: its Table IV and V cells and its Table VI columns), so that one task's
rows finish before the study spends its time on the others.

Budget: every policy of the study trains ``policies.config.study_budget`` of its profile and action frame (each
chosen from a ball learning curve by a rule written before it ran) unless ``TACIT_TRAIN_MAX_STEPS`` sets one
(``study_settings``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from policies.config import STUDY_STEP_OPTION, study_budget
from policies.step_options import AUTO
from tacit_pipeline.common.tasks import task_names

from .plan import SIM_POLICIES, Step, data_stages
from .resources import TacitSettings

CONTROL_TASKS = ("ball", "peg_grid")  # Table VI's tasks in the study: ball 30 and peg_grid 81 trials per seed
PARTS = ("table4", "table5", "table6-seed1", "table6-seed2", "table6-seed3", "reports")
ALIASES = {"sim": ("table4", "table5"), "table6": ("table6-seed1", "table6-seed2", "table6-seed3"), "all": PARTS}
SIM_SEED = 1  # Tables IV and V: training seed 1 (the sim plan's)
PARTS_ENV = "TACIT_STUDY_PARTS"
TASKS_ENV = "TACIT_STUDY_TASKS"


def control_design() -> tuple[tuple[str, ...], tuple[int, ...]]:
    """Table VI's columns and training seeds, as the report renders them (``report.config.ReportConfig``)."""
    from tacit_pipeline.evaluation.report.config import ReportConfig

    rc = ReportConfig()
    return tuple(rc.control_policies), tuple(int(s) for s in rc.seeds)


def split_assets() -> dict[str, str]:
    """{split: rollout asset name} (``evaluation.SPLITS`` inverted)."""
    from .evaluation import SPLITS

    return {split: name for name, split in SPLITS.items()}


@dataclass(frozen=True)
class Cell:
    """One (task, policy, training seed, split) the study measures, and the parts (tables) it belongs to."""

    task: str
    policy: str
    seed: int
    split: str
    parts: tuple[str, ...]

    @property
    def key(self) -> tuple[str, str, int, str]:
        return self.task, self.policy, self.seed, self.split


@dataclass(frozen=True)
class StudyStep:
    """One ``<task>/policy`` partition and the rollout assets of its cells."""

    task: str
    policy: str
    seed: int
    cells: tuple[Cell, ...]

    @property
    def splits(self) -> tuple[str, ...]:
        return tuple(c.split for c in self.cells)

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(p for p in PARTS if any(p in c.parts for c in self.cells))

    @property
    def partition(self) -> str:
        return f"{self.policy}|{self.seed}"

    @property
    def selection(self) -> str:
        assets = split_assets()
        return ",".join([f"{self.task}/policy"] + [f"{self.task}/{assets[s]}" for s in self.splits])

    @property
    def step(self) -> Step:
        return self.selection, self.partition


def _names(values) -> list[str]:
    """The names in ``values``: a name, a comma-separated list or a list of either (blanks dropped)."""
    if isinstance(values, str):
        values = [values]
    return [n.strip() for v in (values or []) for n in str(v).split(",") if n.strip()]


def parse_parts(values) -> tuple[str, ...]:
    """The parts named by ``values`` (a name, a comma-separated list or a list of either; aliases
    expanded), in ``PARTS`` order; None or empty: every part. An unknown name is a one-line error."""
    names = _names(values)
    if not names:
        return PARTS
    out: set[str] = set()
    for n in names:
        if n in ALIASES:
            out |= set(ALIASES[n])
        elif n in PARTS:
            out.add(n)
        else:
            raise ValueError(f"study part {n!r}: expected one of {', '.join(PARTS + tuple(ALIASES))}")
    return tuple(p for p in PARTS if p in out)


def study_tasks() -> tuple[str, ...]:
    """The tasks with a cell in the study: the benchmark's (Tables IV, V), then Table VI's not among them."""
    return tuple(dict.fromkeys(task_names(benchmark=True) + CONTROL_TASKS))


def parse_tasks(values) -> tuple[str, ...] | None:
    """The tasks named by ``values`` (a name, a comma-separated list or a list of either), in
    ``study_tasks`` order; None or empty: None (every task). A task without a study cell is a one-line error."""
    names = set(_names(values))
    if not names:
        return None
    known = study_tasks()
    for n in sorted(names - set(known)):
        raise ValueError(f"study task {n!r}: expected one of {', '.join(known)}")
    return tuple(t for t in known if t in names)


def study_cells() -> list[Cell]:
    """Every cell of Tables IV, V and VI, a cell that two tables share once (with both parts)."""
    policies, seeds = control_design()
    cells: dict[tuple, Cell] = {}

    def add(task: str, policy: str, seed: int, split: str, part: str) -> None:
        key = (task, policy, int(seed), split)
        old = cells.get(key)
        cells[key] = Cell(*key, parts=(old.parts if old else ()) + (part,))

    for task in task_names(benchmark=True):
        for policy in SIM_POLICIES:
            add(task, policy, SIM_SEED, "primary", "table4")
            add(task, policy, SIM_SEED, "heldout", "table5")
    for seed in seeds:
        for task in CONTROL_TASKS:
            for policy in policies:
                add(task, policy, seed, "primary", f"table6-seed{seed}")
    return list(cells.values())


def study_steps(parts=None, tasks=None) -> list[StudyStep]:
    """The cells of ``parts`` (of ``tasks``; None: every task) grouped into steps (one per task, policy and
    seed), in design order."""
    chosen = set(parse_parts(parts))
    kept = parse_tasks(tasks)
    order = list(split_assets())
    steps: dict[tuple, list[Cell]] = {}
    for c in study_cells():
        if chosen & set(c.parts) and (kept is None or c.task in kept):
            steps.setdefault((c.task, c.policy, c.seed), []).append(c)
    return [StudyStep(*k, cells=tuple(sorted(v, key=lambda c: order.index(c.split)))) for k, v in steps.items()]


def order_steps(steps: list[StudyStep], settings: TacitSettings) -> list[StudyStep]:
    """Seed 1's steps, then seed 2's, then seed 3's; within a seed the cheapest first (planned core-seconds:
    training plus every trial at its whole horizon, at the measured rates), ties in design order."""
    from .study_estimate import step_estimate

    cost = {s.step: step_estimate(settings, s.step).seconds for s in steps}
    return [s for _, s in sorted(enumerate(steps), key=lambda t: (t[1].seed, cost[t[1].step], t[0]))]


def rollout_cells(selection: str, partition: str | None) -> list[tuple[str, str, int, str]]:
    """The (task, policy, seed, split) of every rollout asset a plan step materialises."""
    from .evaluation import SPLITS

    if not partition or "|" not in partition:
        return []
    policy, seed = partition.split("|", 1)
    out = []
    for key in selection.split(","):
        task, _, name = key.partition("/")
        if name in SPLITS:
            out.append((task, policy, int(seed), SPLITS[name]))
    return out


def report_steps(parts, tasks=None) -> list[Step]:
    """The reports that render the tables of ``parts``: each Table VI task's report (of ``tasks``; None: every
    task), the benchmark's (where ``tasks`` holds a benchmark task)."""
    chosen = set(parse_parts(parts))
    kept = parse_tasks(tasks) or study_tasks()
    controls = [t for t in CONTROL_TASKS if t in kept
                and ("reports" in chosen or any(p.startswith("table6") for p in chosen))]
    bench = ("reports" in chosen or bool(chosen & {"table4", "table5"})) \
        and bool(set(kept) & set(task_names(benchmark=True)))
    return [(f"{t}/report", None) for t in controls] + ([("benchmark/report", None)] if bench else [])


@dataclass
class StudyPlan:
    """The stages to run; the steps they roll out (cells already stored left out); what is skipped and why."""

    parts: tuple[str, ...]
    stages: list[list[Step]]
    steps: list[StudyStep]
    skipped: list[tuple[StudyStep, list[str]]] = field(default_factory=list)  # every cell stored
    blind_skipped: list[str] = field(default_factory=list)  # object-blind reference splits already stored
    narrowed: list[tuple[StudyStep, list[str]]] = field(default_factory=list)  # some cells stored
    status: dict[tuple, object] = field(default_factory=dict)  # cell key -> stored_runs.StoreStatus
    tasks: tuple[str, ...] | None = None  # the tasks kept; None: every task


def study_settings(settings: TacitSettings) -> TacitSettings:
    """The settings the study runs with: ``settings`` with its profile's study budget
    and action frame (``policies.config.study_budget``) where no budget is set (``train_max_steps`` 0), and the study's
    training-step option (``STUDY_STEP_OPTION``) where ``train_step_option`` is ``auto``; a budget or an option
    set (``TACIT_TRAIN_MAX_STEPS``, ``TACIT_TRAIN_STEP_OPTION``) stays. ``run_all`` passes the result to every
    step it starts."""
    changes: dict = {}
    budget = study_budget(settings.profile, settings.action_frame)
    if settings.train_max_steps <= 0 and budget is not None:
        changes["train_max_steps"] = budget
    if settings.train_step_option == AUTO:
        changes["train_step_option"] = STUDY_STEP_OPTION
    return settings.model_copy(update=changes) if changes else settings


def blind_stage(settings: TacitSettings, steps: list[StudyStep], trained: tuple[str, ...], resume: bool,
                skipped: list[str]) -> list[Step]:
    """One object-blind reference step per task of ``steps`` (its splits: those of the task's cells), less the
    splits stored (with ``resume``; their reasons go to ``skipped``). A task the plan does not train reads the raw
    demonstrations already on this machine, or simulates them first where there are none (``raw_demonstrations``
    in the step)."""
    from .stored_runs import blind_store_status

    names = {"primary": "blind_rollouts", "heldout": "blind_heldout_rollouts"}
    splits: dict[str, set[str]] = {}
    for s in steps:
        splits.setdefault(s.task, set()).update(s.splits)
    out = []
    for task, wanted in splits.items():
        left = []
        for split in (sp for sp in names if sp in wanted):
            status = blind_store_status(settings, task, split) if resume else None
            if status is not None and status.done:
                skipped.append(status.reason)
            else:
                left.append(f"{task}/{names[split]}")
        if left:
            raw = [] if task in trained or settings.manifest_path(task).exists() else [f"{task}/raw_demonstrations"]
            out.append((",".join(raw + left), None))
    return out


def study_plan(settings: TacitSettings, parts=None, resume: bool = True, tasks=None) -> StudyPlan:
    """The study plan for ``parts`` of ``tasks`` (None: every task); with ``resume``, without the cells whose
    summary is stored."""
    from .stored_runs import expected_run, store_status

    parts = parse_parts(parts)
    ordered = order_steps(study_steps(parts, tasks), settings)
    plan = StudyPlan(parts=parts, stages=[], steps=[], tasks=parse_tasks(tasks))
    for s in ordered:
        if not resume:
            plan.steps.append(s)
            continue
        status = {c.key: store_status(settings, expected_run(settings, *c.key)) for c in s.cells}
        plan.status.update(status)
        left = tuple(c for c in s.cells if not status[c.key].done)
        done = [status[c.key].reason for c in s.cells if status[c.key].done]
        if not left:
            plan.skipped.append((s, done))
            continue
        if done:
            plan.narrowed.append((replace(s, cells=left), done))
        plan.steps.append(replace(s, cells=left))
    trained = tuple(dict.fromkeys(s.task for s in plan.steps))  # in the order of their first step
    plan.stages = data_stages(trained) if trained else []
    for seed in sorted({s.seed for s in plan.steps}):
        plan.stages.append([s.step for s in plan.steps if s.seed == seed])
    blind = blind_stage(settings, study_steps(parts, tasks), trained, resume, plan.blind_skipped)
    if blind:
        plan.stages.append(blind)
    reports = report_steps(parts, tasks)
    if reports:
        plan.stages.append(reports)
    return plan
