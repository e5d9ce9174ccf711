"""``run_all --commit-results``: each finished rollout's stored summary committed on its own, nothing else.

After a step finishes, every store entry it wrote (``<reports_dir>/<task>/trials/<entry>``) is added
and committed with the message ``<task> <policy> seed <k> <split>: <n> trials, summary stored``, so a
study on a machine that may go away keeps every finished cell in the checkout's history. A commit
names only the entry's path (``git commit -- <entry>``); the checkout must have no other staged change
(refused in one line, before the study starts and before each commit) and the store must lie inside
it. Nothing outside the store directory is ever added or committed.
"""
from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

from tacit_pipeline.evaluation import trial_store as ts


class CommitRefused(RuntimeError):
    """Why results cannot be committed (one line)."""


def git(repo: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    try:
        r = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True)
    except FileNotFoundError:
        raise CommitRefused("--commit-results: git not found; expected git on PATH") from None
    if check and r.returncode != 0:
        text = (r.stderr or r.stdout).strip().splitlines()
        raise CommitRefused(f"--commit-results: git {' '.join(args[:2])} failed: {text[0] if text else r.returncode}")
    return r


def commit_message(task: str, policy: str, seed: int, split: str, trials: int) -> str:
    return f"{task} {policy} seed {int(seed)} {split}: {int(trials)} trials, summary stored"


@dataclass(frozen=True)
class ResultCommitter:
    """Commits store entries of ``reports_dir`` in the git checkout ``repo``."""

    repo: Path
    reports_dir: Path

    @classmethod
    def open(cls, cwd: str | Path, reports_dir: str | Path) -> "ResultCommitter":
        """The committer of the checkout holding ``cwd``; refused (``CommitRefused``, one line) when
        ``cwd`` is no git checkout, ``reports_dir`` lies outside it, git has no identity to commit
        with, or the checkout has staged changes."""
        cwd = Path(cwd).resolve()
        r = git(cwd, "rev-parse", "--show-toplevel", check=False)
        if r.returncode != 0:
            raise CommitRefused(f"--commit-results: {cwd} is not a git checkout; expected the repository's checkout")
        repo = Path(r.stdout.strip()).resolve()
        reports = (cwd / reports_dir).resolve()
        if not reports.is_relative_to(repo):
            raise CommitRefused(f"--commit-results: reports_dir {reports} lies outside the checkout {repo}; "
                                "expected a directory inside it (TACIT_REPORTS_DIR)")
        if git(repo, "var", "GIT_COMMITTER_IDENT", check=False).returncode != 0:
            raise CommitRefused("--commit-results: git has no committer identity; set user.name and user.email")
        out = cls(repo, reports)
        out.refuse_staged()
        return out

    def staged(self) -> list[str]:
        """Paths (relative to the checkout) with staged changes."""
        return [p for p in git(self.repo, "diff", "--cached", "--name-only", "-z").stdout.split("\0") if p]

    def refuse_staged(self, allowed: Path | None = None) -> None:
        rel = None if allowed is None else allowed.relative_to(self.repo).as_posix()
        other = [p for p in self.staged() if rel is None or not (p == rel or p.startswith(rel + "/"))]
        if other:
            raise CommitRefused(f"--commit-results: the checkout has {len(other)} other staged change(s) (first: "
                                f"{other[0]}); expected none: commit or unstage them (git restore --staged)")

    def entry_of(self, path: str | Path) -> Path:
        """``path`` as a store entry (``<reports_dir>/<task>/trials/<entry>``); anything else is refused."""
        entry = Path(path).resolve()
        cfg = ts.StoreConfig()
        if not (entry.is_relative_to(self.reports_dir) and entry.parent.name == cfg.directory
                and entry.parent.parent.parent == self.reports_dir and entry.is_dir()):
            raise CommitRefused(f"--commit-results: {entry}: expected a store entry "
                                f"{self.reports_dir}/<task>/{cfg.directory}/<entry>")
        return entry

    def commit(self, path: str | Path, message: str) -> str | None:
        """Add and commit the store entry ``path`` alone; returns the commit's id, or None when the entry
        has nothing new to commit."""
        entry = self.entry_of(path)
        self.refuse_staged(entry)
        rel = entry.relative_to(self.repo).as_posix()
        git(self.repo, "add", "--", rel)
        if not git(self.repo, "diff", "--cached", "--name-only", "--", rel).stdout.strip():
            return None
        git(self.repo, "commit", "-q", "-m", message, "--", rel)
        return git(self.repo, "rev-parse", "HEAD").stdout.strip()


def entries_written(reports_dir: str | Path, task: str, policy: str, seed: int, split: str,
                    since: float) -> list[Path]:
    """The store entries of (task, policy, seed, split) whose record was written at or after ``since``
    (a step's start, ``time.time()``)."""
    store = ts.store_dir(reports_dir, task)
    prefix = ts.entry_name(policy, seed, split, "")
    if not store.is_dir():
        return []
    return sorted(p for p in store.glob(f"{prefix}*")
                  if p.is_dir() and (p / ts.RECORD_FILE).is_file() and (p / ts.RECORD_FILE).stat().st_mtime >= since)
