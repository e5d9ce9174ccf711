"""Draw the asset graph of one task group, read from the Dagster definitions, as a PNG.

    PYTHONPATH=. .venv/bin/python docs/img/asset_graph.py docs/img/asset_graph.png

Every task (ball, peg, fruit, peg_grid, cube, handover) has the same group of assets, so the
figure draws one group (``--task``, default ball) with the dependencies the definitions
declare, each asset's partitioning under its name, and the cross-task ``benchmark/report``,
which reads the same-named assets of the benchmark tasks. A layered layout: column = longest
dependency path from a root; an edge that skips columns passes through invisible waypoints,
and rows are ordered by the mean row of each node's neighbours (a few sweeps), so edges do not
cross boxes.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import dagster as dg
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402

from assets.definitions import defs  # noqa: E402
from tacit_pipeline.common.tasks import task_names  # noqa: E402

BENCHMARK_TASKS, TASKS = task_names(benchmark=True), task_names()

BOX_W, BOX_H, COL_W, ROW_H = 2.5, 0.62, 3.4, 0.85
BENCH = dg.AssetKey(["benchmark", "report"])
FILL = {None: "#e8eef7", "episode": "#fdf0d5", "policy": "#e3f2e1", "policy x seed": "#e3f2e1", "bench": "#f3e5f5"}
SWEEPS = 4


def partition_label(node) -> str | None:
    """How an asset is partitioned, in words (None: not partitioned)."""
    p = node.partitions_def
    if p is None:
        return None
    if isinstance(p, dg.DynamicPartitionsDefinition):
        return "episode"
    if isinstance(p, dg.MultiPartitionsDefinition):
        return " x ".join(p.partition_dimension_names)
    return "policy"


def task_graph(task: str) -> tuple[list, list[tuple]]:
    """Nodes (the task's asset keys and benchmark/report) and edges (parent, child)."""
    graph = defs.resolve_asset_graph()
    keys = sorted((k for k in graph.get_all_asset_keys() if k.path[0] == task), key=lambda k: k.to_user_string())
    edges = [(p, k) for k in keys for p in graph.get(k).parent_keys if p.path[0] == task]
    edges += [(dg.AssetKey([task, p.path[-1]]), BENCH) for p in graph.get(BENCH).parent_keys
              if p.path[0] == BENCHMARK_TASKS[0]]
    return keys + [BENCH], edges


def layered(nodes: list, edges: list[tuple]) -> tuple[dict, dict]:
    """Positions of nodes and waypoints, and each edge's chain of points (a Sugiyama-style layout)."""
    parents = {n: [p for p, c in edges if c == n] for n in nodes}
    col: dict = {}

    def depth(n):
        if n not in col:
            col[n] = 1 + max((depth(p) for p in parents[n]), default=-1)
        return col[n]

    for n in nodes:
        depth(n)
    chains, links = {}, []
    for p, c in edges:  # waypoints in every skipped column
        chain = [p] + [("via", p, c, k) for k in range(col[p] + 1, col[c])] + [c]
        for w in chain[1:-1]:
            col[w] = w[3]
        chains[(p, c)] = chain
        links += list(zip(chain, chain[1:]))
    layers: dict[int, list] = {}
    for n in col:
        layers.setdefault(col[n], []).append(n)
    row = {}
    for ns in layers.values():
        ns.sort(key=lambda n: str(n))
        row.update({n: float(i) for i, n in enumerate(ns)})
    up = {n: [a for a, b in links if b == n] for n in col}
    down = {n: [b for a, b in links if a == n] for n in col}
    for sweep in range(SWEEPS):
        order = sorted(layers)[1:] if sweep % 2 == 0 else sorted(layers, reverse=True)[1:]
        nbrs = up if sweep % 2 == 0 else down
        for c in order:
            layers[c].sort(key=lambda n: (sum(row[m] for m in nbrs[n]) / len(nbrs[n]) if nbrs[n] else row[n],
                                          str(n)))
            row.update({n: float(i) for i, n in enumerate(layers[c])})
    pos = {}
    for ns in layers.values():
        for i, n in enumerate(ns):
            pos[n] = (col[n] * COL_W, -(i - (len(ns) - 1) / 2) * ROW_H)
    return pos, chains


def draw(task: str, out: Path) -> None:
    graph = defs.resolve_asset_graph()
    nodes, edges = task_graph(task)
    pos, chains = layered(nodes, edges)
    boxes = {n: pos[n] for n in nodes}
    xs, ys = [x for x, _ in boxes.values()], [y for _, y in boxes.values()]
    width, height = max(xs) - min(xs) + BOX_W + 0.4, max(ys) - min(ys) + BOX_H + 1.0
    fig, ax = plt.subplots(figsize=(width * 0.6, height * 0.6 + 0.7))  # + the title
    for n, (x, y) in boxes.items():
        label = "bench" if n == BENCH else partition_label(graph.get(n))
        ax.add_patch(FancyBboxPatch((x - BOX_W / 2, y - BOX_H / 2), BOX_W, BOX_H, boxstyle="round,pad=0.04",
                                    fc=FILL[label], ec="#4a5a70", lw=1.1))
        name = "benchmark/report" if n == BENCH else n.path[-1]
        sub = label not in (None, "bench")
        ax.text(x, y + (0.1 if sub else 0), name, ha="center", va="center", fontsize=9.5, family="monospace")
        if sub:
            ax.text(x, y - 0.17, f"one per {label}", ha="center", va="center", fontsize=8.5, color="#555")
    for (_, c), chain in chains.items():
        # leave a box (or a waypoint) at its right edge, enter the next at its left edge; a waypoint is a
        # straight pass through its column, the column gaps hold horizontal S-curves
        verts = [(pos[chain[0]][0] + BOX_W / 2, pos[chain[0]][1])]
        codes = [MplPath.MOVETO]
        for n in chain[1:]:
            (x0, y0), (x1, y1) = verts[-1], (pos[n][0] - BOX_W / 2, pos[n][1])
            mid = (x0 + x1) / 2
            verts += [(mid, y0), (mid, y1), (x1, y1)]
            codes += [MplPath.CURVE4] * 3
            if n is not chain[-1]:
                verts.append((pos[n][0] + BOX_W / 2, y1))
                codes.append(MplPath.LINETO)
        dashed = c == BENCH and task not in BENCHMARK_TASKS
        ax.add_patch(FancyArrowPatch(path=MplPath(verts, codes), arrowstyle="-|>", mutation_scale=11,
                                     color="#6b7b90", lw=1.0, ls="--" if dashed else "-"))
    others = ", ".join(t for t in TASKS if t != task)
    ax.set_title(f"The assets of one task, {task}/<name> (the same group for {others}); arrows: the\n"
                 "dependencies declared in assets.definitions. benchmark/report reads these assets of "
                 f"{', '.join(BENCHMARK_TASKS)}", fontsize=9.5)
    ax.set_xlim(min(xs) - BOX_W / 2 - 0.2, max(xs) + BOX_W / 2 + 0.2)
    ax.set_ylim(min(ys) - BOX_H / 2 - 0.5, max(ys) + BOX_H / 2 + 0.5)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--task", default="ball", choices=TASKS)
    a = ap.parse_args(argv)
    draw(a.task, a.out)


if __name__ == "__main__":
    main()
