"""Per-trial summaries that accumulate across runs and machines (ours; docs/results-store.md).

Every finished closed-loop run of one (task, policy, training seed, split) is stored under
``<reports_dir>/<task>/trials/`` as one directory ``<policy>__seed<k>__<split>__<digest>/``:

* ``trials.csv``: one row per trial, the columns of ``metrics.summarise_trials`` (whatever it
  returns; the trial keys task, split, policy, seed, trial among them), no per-step data;
* ``run.json``: the run's key, its trial design (placements, trials per placement, evaluation
  seeds, horizon, control rate, actions per policy call), its settings (profile, training budget
  and schedule horizon of the checkpoint, digests of its training and observation configs, the
  simulator settings), ``digest`` (of design and settings: the directory name's last part), the
  provenance (``common.provenance``: commit, dirty tree, CPU, torch, date), a ``run_id`` and the
  kind of every CSV column, so that a read gives back the dtypes that were written;
* ``attention.csv`` (optional; ``run.json``'s ``attention`` gives its file and frame count): every frame the
  attention-localisation table keeps (paper §IV-D, ``metrics.attention_frame_errors``: first 9 s, before the first
  tactile activation) of the run's trials, ``trial, time, centroid_err, peak_err``, so that the table is computed
  from the store as from the per-step log (framewise medians over the pooled frames). Entries written before it
  have none: their attention frames were not stored.

The directory is written aside and renamed into place (``atomic.atomic_dir_write``): a later
run of the same key and settings replaces it whole, a failed write leaves the earlier one, and a
run of another design or other settings has another digest, hence its own directory.

Reports read every stored summary (``read_store``) and pick one per report cell
(``select_sources``): the no-pooling rule. A cell is a (task, split, policy, seed); summaries of
different settings are never pooled into one cell, and a report shows only runs of its settings' training
budget. Where several exist, the one with the most trials is shown, then the newest; the others are listed
as shadowed and the cell is marked.
A per-step log of this machine whose run has no stored summary is summarised and used only for a
cell that has no stored summary at all.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from tacit_pipeline.common.atomic import atomic_dir_write, ensure_dir_store
from tacit_pipeline.evaluation.metrics import ATTENTION_FRAME_FIELDS, summarise_trials

STORE_FORMAT = "tacit-trial-summary-v1"
KEY_FIELDS = ("task", "policy", "seed", "split")
CELL_FIELDS = ("task", "split", "policy", "seed")
SUMMARY_FILE = "trials.csv"
RECORD_FILE = "run.json"
ATTENTION_FILE = "attention.csv"  # optional: the attention table's kept frames (metrics.attention_frame_errors)
ATTENTION_FIELD = "attention"  # run.json's record of it: {"file": ATTENTION_FILE, "frames": n}
ATTENTION_KINDS = dict(zip(ATTENTION_FRAME_FIELDS, ("int", "float", "float", "float")))
RECORD_FIELDS = ("format", "key", "digest", "design", "settings", "provenance", "run_id", "trials", "columns")
KINDS = ("bool", "boolean", "int", "float", "str")  # boolean: nullable (True, False or empty)
RUN_ID_COLUMN = "run_id"  # the per-step log's column naming the run whose summary was stored
SOURCE_COLUMN = "source"  # the selected summaries' column naming where each trial came from
LOCAL_LABEL = "local log "  # source prefix of a per-step log without a stored summary


@dataclass(frozen=True)
class StoreConfig:
    """The store's layout."""

    directory: str = "trials"  # under <reports_dir>/<task>/
    separator: str = "__"  # between the parts of an entry's name
    digest_chars: int = 8  # hex characters of the design/settings digest in the name
    run_id_chars: int = 12


def store_dir(reports_dir: str | os.PathLike, task: str, config: StoreConfig = StoreConfig()) -> Path:
    """``<reports_dir>/<task>/trials``."""
    return Path(reports_dir) / task / config.directory


def record_digest(obj, chars: int = StoreConfig.digest_chars) -> str:
    """First ``chars`` hex digits of the SHA-256 of ``obj`` as canonical JSON (sorted keys)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:chars]


def design_record(rollout) -> dict:
    """The trial design of a ``rollout.RolloutConfig`` as the closed loop ran it (its task's control
    rate, the split's placements and the checkpoint's actions per call already applied)."""
    steps = getattr(rollout, "n_action_steps", None)
    return {"placements": [int(p) for p in rollout.placements],
            "trials_per_placement": int(rollout.trials_per_placement),
            "session_seeds": [int(s) for s in rollout.session_seeds],
            "horizon_s": float(rollout.horizon_s), "control_rate_hz": float(rollout.fps),
            "n_action_steps": None if steps is None else int(steps)}


def settings_digest(design: dict, settings: dict, config: StoreConfig = StoreConfig()) -> str:
    """The digest that separates runs of different design or settings (the entry name's last part)."""
    return record_digest({"design": design, "settings": settings}, config.digest_chars)


def entry_name(policy: str, seed: int, split: str, digest: str, config: StoreConfig = StoreConfig()) -> str:
    """``<policy>__seed<k>__<split>__<digest>``."""
    return config.separator.join([str(policy), f"seed{int(seed)}", str(split), str(digest)])


def new_run_id(config: StoreConfig = StoreConfig()) -> str:
    return uuid.uuid4().hex[: config.run_id_chars]


def column_kind(series: pd.Series) -> str:
    """How a summary column is written and read back: bool, boolean (nullable), int, float or str."""
    if isinstance(series.dtype, pd.BooleanDtype):
        return "boolean"
    if pd.api.types.is_bool_dtype(series):
        return "bool"
    if pd.api.types.is_integer_dtype(series):
        return "int"
    if pd.api.types.is_float_dtype(series):
        return "float"
    return "str"


# --------------------------------------------------------------------------- writing


def write_summary(reports_dir: str | os.PathLike, summary: pd.DataFrame, *, task: str, policy: str, seed: int,
                  split: str, design: dict, settings: dict, provenance: dict | None, run_id: str | None = None,
                  attention: pd.DataFrame | None = None, config: StoreConfig = StoreConfig()) -> Path:
    """Store one run's per-trial ``summary`` (``metrics.summarise_trials`` of its log) with what
    produced it; returns the entry directory. ``attention`` (``metrics.attention_frame_errors`` of the same log,
    where it carries the attention columns; zero rows for a policy without attention) is stored beside it as
    ``attention.csv``, in the same atomic write. A summary or attention row of another key, or an attention
    frame of a trial the summary lacks, is refused (one line)."""
    key = {"task": str(task), "policy": str(policy), "seed": int(seed), "split": str(split)}
    what = f"trial summary {task}/{policy}/seed{seed}/{split}"
    if summary is None or summary.empty:
        raise ValueError(f"{what}: expected at least one trial, got none")
    df = summary.reset_index(drop=True).copy()
    for i, (name, value) in enumerate(key.items()):
        if name not in df.columns:
            df.insert(min(i, len(df.columns)), name, value)
        elif not (df[name].astype(str) == str(value)).all():
            bad = df.loc[df[name].astype(str) != str(value), name].iloc[0]
            raise ValueError(f"{what}: field '{name}': expected {value!r} in every row, got {bad!r}")
    frames = None if attention is None else _attention_frames(attention, key, set(df["trial"].astype(int)), what)
    digest = settings_digest(design, settings, config)
    record = {"format": STORE_FORMAT, "key": key, "digest": digest, "design": design, "settings": settings,
              "provenance": provenance, "run_id": run_id or new_run_id(config), "trials": int(len(df)),
              "columns": {str(c): column_kind(df[c]) for c in df.columns}}
    if frames is not None:
        record[ATTENTION_FIELD] = {"file": ATTENTION_FILE, "frames": int(len(frames))}
    csv = df.to_csv(index=False).encode()
    js = (json.dumps(record, indent=1, sort_keys=True, default=str) + "\n").encode()
    att = None if frames is None else frames.to_csv(index=False).encode()

    def write(tmp: Path) -> None:
        tmp.mkdir(parents=True)
        (tmp / SUMMARY_FILE).write_bytes(csv)
        if att is not None:
            (tmp / ATTENTION_FILE).write_bytes(att)
        (tmp / RECORD_FILE).write_bytes(js)

    target = store_dir(reports_dir, task, config) / entry_name(policy, seed, split, digest, config)
    return atomic_dir_write(target, write)


def _attention_frames(attention: pd.DataFrame, key: dict, trials: set[int], what: str) -> pd.DataFrame:
    """The ``ATTENTION_FRAME_FIELDS`` of one run's kept attention frames, checked against its key and trials."""
    missing = [c for c in ATTENTION_FRAME_FIELDS if c not in attention.columns]
    if missing:
        raise ValueError(f"{what}: attention field '{missing[0]}': expected the columns of "
                         f"metrics.attention_frame_errors ({', '.join(ATTENTION_FRAME_FIELDS)}), got none")
    for name, value in key.items():
        if name in attention.columns and not (attention[name].astype(str) == str(value)).all():
            bad = attention.loc[attention[name].astype(str) != str(value), name].iloc[0]
            raise ValueError(f"{what}: attention field '{name}': expected {value!r} in every row, got {bad!r}")
    frames = attention[list(ATTENTION_FRAME_FIELDS)].reset_index(drop=True)
    frames = frames.astype({c: ("int64" if k == "int" else "float64") for c, k in ATTENTION_KINDS.items()})
    extra = sorted(set(frames["trial"]) - trials)
    if extra:
        raise ValueError(f"{what}: attention field 'trial': expected a trial of the summary, got {extra[0]!r}")
    return frames


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class StoredSummary:
    """One run's per-trial summary and its record (``provenance`` None: a local log, none recorded)."""

    source: str  # where it came from, as the report names it
    record: dict
    trials: pd.DataFrame
    local: bool = False  # a per-step log of this machine with no stored summary (``unstored_logs``)
    attention: pd.DataFrame | None = None  # the kept attention frames (``attention.csv``); None: not stored

    @property
    def cell(self) -> tuple:
        k = self.record["key"]
        return tuple(k[f] for f in CELL_FIELDS)

    @property
    def date(self) -> str:
        return str((self.record.get("provenance") or {}).get("date") or "")


def _bad(path: Path, field: str, expected: str, got) -> ValueError:
    text = repr(got)
    return ValueError(f"trial summary {path}: field '{field}': expected {expected}, got "
                      f"{text[:60] + '...' if len(text) > 60 else text}")


def _parse(values: pd.Series, kind: str, path: Path, column: str) -> pd.Series:
    """The CSV text of one column as ``kind``; a value that is not one is a one-line error."""
    if kind in ("bool", "boolean"):
        table = {"True": True, "False": False, "true": True, "false": False}
        nullable = kind == "boolean"
        bad = ~values.isin(list(table) + ([""] if nullable else []))
        if bad.any():
            i = int(bad.to_numpy().nonzero()[0][0])
            raise _bad(path, column, f"True or False{' or empty' if nullable else ''} (row {i + 1})", values.iloc[i])
        return values.map(table).astype("boolean") if nullable else values.map(table).astype(bool)
    if kind in ("int", "float"):
        num = pd.to_numeric(values.where(values != "", None), errors="coerce")
        bad = num.isna() & (values != "") if kind == "float" else num.isna()
        if not bad.any() and kind == "int":
            bad = num != num.round()
        if bad.any():
            i = int(bad.to_numpy().nonzero()[0][0])
            raise _bad(path, column, f"{'an integer' if kind == 'int' else 'a number or empty'} (row {i + 1})",
                       values.iloc[i])
        return num.astype("int64") if kind == "int" else num.astype("float64")
    return values.where(values != "", np.nan).astype("str")  # empty: missing, as written


def _check_record(rec, path: Path, name: str | None, task: str | None, config: StoreConfig) -> dict:
    if not isinstance(rec, dict):
        raise _bad(path, "record", "a JSON object", type(rec).__name__)
    for f in RECORD_FIELDS:
        if f not in rec:
            raise _bad(path, f, f"the field (a {STORE_FORMAT} record has {', '.join(RECORD_FIELDS)})", "nothing")
    if rec["format"] != STORE_FORMAT:
        raise _bad(path, "format", repr(STORE_FORMAT), rec["format"])
    key = rec["key"]
    if not isinstance(key, dict) or any(f not in key for f in KEY_FIELDS):
        raise _bad(path, "key", f"an object with {', '.join(KEY_FIELDS)}", key)
    if not isinstance(key["seed"], int) or isinstance(key["seed"], bool):
        raise _bad(path, "key.seed", "an integer training seed", key["seed"])
    if task is not None and key["task"] != task:
        raise _bad(path, "key.task", f"{task!r} (the task directory it lies in)", key["task"])
    if not isinstance(rec["design"], dict) or not isinstance(rec["settings"], dict):
        raise _bad(path, "design", "objects 'design' and 'settings'", type(rec["design"]).__name__)
    digest = settings_digest(rec["design"], rec["settings"], config)
    if rec["digest"] != digest:
        raise _bad(path, "digest", f"{digest!r} (the digest of its design and settings)", rec["digest"])
    if name is not None and name != entry_name(key["policy"], key["seed"], key["split"], digest, config):
        raise _bad(path, "key", f"the directory name {name!r} to be "
                   f"{entry_name(key['policy'], key['seed'], key['split'], digest, config)!r}", key)
    cols = rec["columns"]
    if not isinstance(cols, dict) or not cols or any(k not in KINDS for k in cols.values()):
        raise _bad(path, "columns", f"an object column -> one of {', '.join(KINDS)}", cols)
    if not isinstance(rec["trials"], int) or rec["trials"] < 1:
        raise _bad(path, "trials", "a positive number of trials", rec["trials"])
    return rec


def read_summary(entry: str | os.PathLike, label: str | None = None, task: str | None = None,
                 config: StoreConfig = StoreConfig()) -> StoredSummary:
    """One stored run (an entry directory of ``write_summary``), dtypes as written. Anything
    malformed is a ValueError of one line naming the file, the field and what was expected."""
    entry = ensure_dir_store(entry)
    rec_path, csv_path = entry / RECORD_FILE, entry / SUMMARY_FILE
    for p in (rec_path, csv_path):
        if not p.is_file():
            raise _bad(p, "file", f"{p.name} in every entry of the store", "no such file")
    try:
        rec = json.loads(rec_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise _bad(rec_path, "record", "JSON", f"{type(exc).__name__} at {getattr(exc, 'pos', '?')}") from None
    rec = _check_record(rec, rec_path, entry.name, task, config)
    try:
        raw = pd.read_csv(io.BytesIO(csv_path.read_bytes()), dtype=str, keep_default_na=False, na_filter=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise _bad(csv_path, "rows", "a CSV table with a header row", str(exc).splitlines()[0]) from None
    missing = [c for c in rec["columns"] if c not in raw.columns]
    if missing:
        raise _bad(csv_path, missing[0], f"the column (run.json lists {len(rec['columns'])})", "no such column")
    extra = [c for c in raw.columns if c not in rec["columns"]]
    if extra:
        raise _bad(csv_path, extra[0], "only the columns run.json lists", "an unlisted column")
    if len(raw) != rec["trials"]:
        raise _bad(csv_path, "trials", f"{rec['trials']} rows (run.json)", len(raw))
    df = pd.DataFrame({c: _parse(raw[c], rec["columns"][c], csv_path, c) for c in raw.columns})  # the CSV's order
    for f in KEY_FIELDS:
        if f in df.columns and not (df[f].astype(str) == str(rec["key"][f])).all():
            bad = df.loc[df[f].astype(str) != str(rec["key"][f]), f].iloc[0]
            raise _bad(csv_path, f, f"{rec['key'][f]!r} in every row (run.json key)", bad)
    attention = _read_attention(entry, rec, set(df["trial"].astype(int)) if "trial" in df else set())
    return StoredSummary(source=label or str(entry), record=rec, trials=df, attention=attention)


def _read_attention(entry: Path, rec: dict, trials: set[int]) -> pd.DataFrame | None:
    """An entry's ``attention.csv`` as run.json records it (None where neither has it); anything malformed (a file
    without its record or a record without its file, a header, kind, row count or trial that does not match, an
    error that is not a finite distance >= 0) is a one-line error naming the file, the field and the expectation."""
    path, rec_path = entry / ATTENTION_FILE, entry / RECORD_FILE
    meta = rec.get(ATTENTION_FIELD)
    if meta is None:
        if path.exists():
            raise _bad(rec_path, ATTENTION_FIELD, f"a record of the {ATTENTION_FILE} the entry holds", "nothing")
        return None
    if not isinstance(meta, dict) or meta.get("file") != ATTENTION_FILE or not isinstance(meta.get("frames"), int) \
            or isinstance(meta.get("frames"), bool) or meta["frames"] < 0:
        raise _bad(rec_path, ATTENTION_FIELD, f"an object {{'file': {ATTENTION_FILE!r}, 'frames': n >= 0}}", meta)
    if not path.is_file():
        raise _bad(path, "file", f"{ATTENTION_FILE} (run.json records {meta['frames']} attention frames)",
                   "no such file")
    try:
        raw = pd.read_csv(io.BytesIO(path.read_bytes()), dtype=str, keep_default_na=False, na_filter=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise _bad(path, "rows", "a CSV table with a header row", str(exc).splitlines()[0]) from None
    if list(raw.columns) != list(ATTENTION_FRAME_FIELDS):
        raise _bad(path, "columns", f"exactly {', '.join(ATTENTION_FRAME_FIELDS)}", ", ".join(map(str, raw.columns)))
    if len(raw) != meta["frames"]:
        raise _bad(path, "frames", f"{meta['frames']} rows (run.json)", len(raw))
    df = pd.DataFrame({c: _parse(raw[c], k, path, c) for c, k in ATTENTION_KINDS.items()})
    for c in ("time", "centroid_err", "peak_err"):
        v = df[c].to_numpy(np.float64)
        bad = ~np.isfinite(v) | ((v < 0) if c != "time" else False)
        if bad.any():
            i = int(bad.nonzero()[0][0])
            raise _bad(path, c, f"a finite {'time' if c == 'time' else 'distance >= 0'} (row {i + 1})", raw[c].iloc[i])
    extra = ~df["trial"].isin(list(trials))
    if extra.any():
        i = int(extra.to_numpy().nonzero()[0][0])
        raise _bad(path, "trial", f"a trial of {SUMMARY_FILE} (row {i + 1})", raw["trial"].iloc[i])
    return df


def read_store(reports_dir: str | os.PathLike, tasks, config: StoreConfig = StoreConfig()) -> list[StoredSummary]:
    """Every stored summary of ``tasks``, named by its path relative to ``reports_dir``. Hidden
    names (a writer's temporaries) are skipped; an interrupted swap is recovered first."""
    out = []
    for task in tasks:
        d = store_dir(reports_dir, task, config)
        if not d.is_dir():
            continue
        entries = [p for p in d.iterdir() if p.is_dir()]
        names = {p.name for p in entries if not p.name.startswith(".")}
        names |= {p.name[1:].split(".old-")[0] for p in entries if p.name.startswith(".") and ".old-" in p.name}
        for name in sorted(names):
            out.append(read_summary(d / name, f"{task}/{config.directory}/{name}", task, config))
    return out


def unstored_logs(logs: dict[str, pd.DataFrame], entries: list[StoredSummary]) -> list[StoredSummary]:
    """Per-step logs of this machine (``{label: log}``, one run each) whose run has no stored
    summary among ``entries`` (a log without a ``run_id`` column: an earlier run's), summarised
    as local sources without provenance."""
    known = {e.record["run_id"] for e in entries}
    out = []
    for label, log in logs.items():
        rid = str(log[RUN_ID_COLUMN].iloc[0]) if RUN_ID_COLUMN in log and len(log) else f"{LOCAL_LABEL}{label}"
        if rid in known or log.empty:
            continue
        s = summarise_trials(log.drop(columns=[RUN_ID_COLUMN], errors="ignore"))
        for cell, g in s.groupby([c for c in CELL_FIELDS if c in s.columns], sort=True):
            key = dict(zip([c for c in CELL_FIELDS if c in s.columns], cell))
            key.setdefault("split", "primary")
            rec = {"key": {k: (int(v) if k == "seed" else str(v)) for k, v in key.items()}, "provenance": None,
                   "run_id": rid, "design": None, "settings": None, "digest": None, "trials": int(len(g))}
            out.append(StoredSummary(source=f"{LOCAL_LABEL}{label}", record=rec, trials=g.reset_index(drop=True),
                                     local=True))
    return out


def cell_rank(e: StoredSummary) -> tuple:
    """Sort key of the no-pooling rule: stored before local, most trials, newest, then by name."""
    return (1 if e.local else 0, -int(e.record["trials"]), _neg_date(e.date), e.source)


OTHER_BUDGET = "another budget"  # ``shadowed_by`` of a summary left out for its training budget
REFERENCE_FIELD = "reference"  # a settings field naming an untrained reference run (evaluation.blind_replay)


def is_reference(e: StoredSummary) -> bool:
    """True for a reference run that was never trained (its settings name ``REFERENCE_FIELD``, as the object-blind
    replay's do): it has no training budget nor step option and belongs beside every budget's policies."""
    return bool((e.record.get("settings") or {}).get(REFERENCE_FIELD))


def budget_of(e: StoredSummary) -> int | None:
    """The training budget (steps) a summary's checkpoint was trained for; None where unrecorded (a local log)."""
    b = (e.record.get("settings") or {}).get("budget_steps")
    return int(b) if isinstance(b, (int, float)) and not isinstance(b, bool) else None


OTHER_STEP_OPTION = "another training step"  # ``shadowed_by`` of a summary left out for its step option
BASELINE_STEP = "baseline"


def step_option_of(e: StoredSummary) -> str | None:
    """The training-step option of a summary's run: its settings' ``step_option``, recorded only where it is
    not the baseline (``policies.checkpoint_info.settings_record``); None for a reference run (never trained)."""
    if is_reference(e):
        return None
    return str((e.record.get("settings") or {}).get("step_option", BASELINE_STEP))


OTHER_ACTION_FRAME = "another action frame"  # ``shadowed_by`` of a summary left out for its action frame


def action_frame_of(e: StoredSummary) -> str | None:
    """The action frame of a summary's policy, by name (its settings' ``action_frame``: ``"absolute"``, the
    paper's joint targets, or ``"relative"``); None where unrecorded (a local log without a record)."""
    st = e.record.get("settings") or {}
    return str(st["action_frame"]) if "action_frame" in st else None


def _neg_date(date: str) -> float:
    try:
        return -pd.Timestamp(date).timestamp() if date else math.inf
    except ValueError:
        return math.inf


def select_sources(entries: list[StoredSummary], budget: int | None = None,
                   step_option: str | None = None,
                   action_frame: str | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The no-pooling rule: one summary per cell (task, split, policy, seed) and, with ``budget``, only runs
    trained for ``budget`` steps (a report compares policies of one budget: `make run`'s report its 2,000-step
    runs, the study's its 8,000-step ones; the others are listed with ``shadowed_by`` ``OTHER_BUDGET``); with
    ``step_option``, only runs of that training step (``step_option_of``; others: ``OTHER_STEP_OPTION``); with
    ``action_frame``, only runs of that action frame (``action_frame_of``; others, and records that do not name
    one: ``OTHER_ACTION_FRAME``): a table never pools the paper's absolute-action policies with relative ones. A
    reference run (``is_reference``: not trained, e.g. the object-blind replay) is kept whatever the filters.
    Among a cell's summaries: ``cell_rank``. Returns the per-trial
    rows of the chosen summaries (with ``source`` and ``run_id`` columns; a bool column that some
    chosen summary lacks becomes pandas' nullable boolean, missing there) and one row per entry
    describing it (``sources``: where it came from, what produced it, ``used``, ``shadowed_by``)."""
    by_cell: dict[tuple, list[StoredSummary]] = {}
    chosen, rows = [], []
    for e in entries:
        if is_reference(e):  # not trained: beside every budget's and every step option's policies
            by_cell.setdefault(tuple(e.cell), []).append(e)
        elif budget is not None and budget_of(e) not in (None, budget):  # never in a table of another budget
            rows.append(_source_row(e, tuple(e.cell), used=False, shadowed_by=OTHER_BUDGET, candidates=1))
        elif step_option is not None and e.record.get("settings") and step_option_of(e) != step_option:
            rows.append(_source_row(e, tuple(e.cell), used=False, shadowed_by=OTHER_STEP_OPTION, candidates=1))
        elif action_frame is not None and e.record.get("settings") and action_frame_of(e) != action_frame:
            rows.append(_source_row(e, tuple(e.cell), used=False, shadowed_by=OTHER_ACTION_FRAME, candidates=1))
        else:
            by_cell.setdefault(tuple(e.cell), []).append(e)
    for cell in sorted(by_cell, key=lambda c: tuple(map(str, c))):
        ranked = sorted(by_cell[cell], key=cell_rank)
        chosen.append(ranked[0])
        for i, e in enumerate(ranked):
            rows.append(_source_row(e, cell, used=i == 0, shadowed_by="" if i == 0 else ranked[0].source,
                                    candidates=len(ranked)))
    frames = []
    for e in chosen:
        t = e.trials.copy()
        t[SOURCE_COLUMN], t[RUN_ID_COLUMN] = e.source, e.record["run_id"]
        frames.append(t)
    summaries = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    bools = {c for t in frames for c in t.columns if column_kind(t[c]) == "bool"}
    # a column another shown summary of the same task has (another task's stage columns are not missing here)
    task_columns: dict[str, dict[str, None]] = {}
    for e, t in zip(chosen, frames):
        task_columns.setdefault(str(e.cell[0]), {}).update(dict.fromkeys(t.columns))
    lacks = {e.source: ", ".join(c for c in task_columns[str(e.cell[0])] if c not in t.columns)
             for e, t in zip(chosen, frames)}
    for c in bools:
        if summaries[c].isna().any():  # a column some chosen summary lacks: missing there, never True or False
            summaries[c] = summaries[c].astype("boolean")
    for r in rows:
        r["lacks"] = lacks.get(r["source"], "") if r["used"] else ""
    rows.sort(key=lambda r: (tuple(str(r[f]) for f in CELL_FIELDS), not r["used"]))
    return summaries, pd.DataFrame(rows, columns=SOURCE_FIELDS)


SOURCE_FIELDS = ("task", "split", "policy", "seed", "trials", "source", "run_id", "commit", "dirty", "date",
                 "cpu", "isa", "torch", "profile", "action_frame", "step_option", "budget_steps", "schedule_steps",
                 "design", "digest",
                 "used", "shadowed_by", "candidates", "lacks")


def _source_row(e: StoredSummary, cell: tuple, used: bool, shadowed_by: str, candidates: int) -> dict:
    prov = e.record.get("provenance") or {}
    code, cpu = prov.get("code") or {}, prov.get("cpu") or {}
    st = e.record.get("settings") or {}
    return dict(zip(CELL_FIELDS, cell), trials=int(e.record["trials"]), source=e.source,
                run_id=e.record["run_id"], commit=code.get("commit"), dirty=code.get("dirty"),
                date=prov.get("date"), cpu=cpu.get("model"),
                isa=None if not cpu else " ".join(cpu.get("isa") or []) or "none of the recorded flags",
                torch=prov.get("torch"), profile=st.get("profile"), action_frame=st.get("action_frame"),
                step_option=step_option_of(e) if st else None, budget_steps=st.get("budget_steps"),
                schedule_steps=st.get("schedule_steps"), design=e.record.get("design"),
                digest=e.record.get("digest"), used=used, shadowed_by=shadowed_by, candidates=candidates, lacks="")


@dataclass(frozen=True)
class StoredAttention:
    """The attention frames the chosen summaries stored (``selected_attention``)."""

    frames: pd.DataFrame  # CELL_FIELDS then ATTENTION_FRAME_FIELDS, every chosen stored summary with attention.csv
    unstored: tuple[tuple, ...]  # cells whose chosen stored summary has no attention.csv (written before it)


def selected_attention(entries: list[StoredSummary], summaries: pd.DataFrame) -> StoredAttention:
    """The stored attention frames of the summaries ``select_sources`` chose (its ``summaries``' ``source``), one cell
    each (the no-pooling rule), and the cells whose chosen summary stored none. Local logs are not in either: the
    report reads their frames from the log."""
    cols = list(CELL_FIELDS) + list(ATTENTION_FRAME_FIELDS)
    chosen = set() if summaries is None or summaries.empty else set(summaries[SOURCE_COLUMN].astype(str))
    frames, unstored = [], []
    for e in entries:
        if e.local or e.source not in chosen:
            continue
        if e.attention is None:
            unstored.append(tuple(e.cell))
        elif len(e.attention):
            frames.append(e.attention.assign(**dict(zip(CELL_FIELDS, e.cell)))[cols])
    return StoredAttention(frames=pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=cols),
                           unstored=tuple(sorted(unstored, key=lambda c: tuple(map(str, c)))))


def selected_logs(logs: dict[str, pd.DataFrame], summaries: pd.DataFrame) -> pd.DataFrame | None:
    """The per-step rows of those local logs whose run is the one chosen for its cell (so that a
    figure drawn from them shows the trials the tables count); None when there are none."""
    if summaries is None or summaries.empty or not logs:
        return None
    wanted = set(summaries[RUN_ID_COLUMN].astype(str))
    keep = []
    for label, log in logs.items():
        rid = str(log[RUN_ID_COLUMN].iloc[0]) if RUN_ID_COLUMN in log and len(log) else f"{LOCAL_LABEL}{label}"
        if rid in wanted:
            keep.append(log.drop(columns=[RUN_ID_COLUMN], errors="ignore"))
    return pd.concat(keep, ignore_index=True) if keep else None
