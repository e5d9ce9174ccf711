"""Every paper value has one owner: a literal in exactly one place under tacit_pipeline/, policies/, assets/.

The tree is read as Python (ast): a paper value "appears" where a literal is bound to one of the
names that parameter goes by (a dataclass field, a function default, a keyword argument, an
assignment). Every other use must read it from that owner.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("tacit_pipeline", "policies", "assets")

# paper parameter -> (names it is bound to anywhere in the tree, its value)
PAPER_VALUES = {
    "activation depth 8.5 mm": ({"active_depth"}, 0.0085),
    "horizon 30 s": ({"horizon_s", "max_time", "eval_horizon_s", "horizon"}, 30.0),
    "sigma": ({"sigma"}, 0.025),
    "L": ({"horizon"}, 120),
    "eta": ({"eta"}, 0.1),
    "delta": ({"min_lead"}, 5),
    "theta_on": ({"theta_on"}, 5),
    "median window": ({"median_window", "window"}, 5),
    "n_first": ({"onset_frames", "n_first"}, 8),
    # the task registry's and the point clouds' values (common/tasks.py, labels/clouds.py, policies/config.py)
    "robot control rate 20 Hz": ({"control_hz", "fps", "expected_fps"}, 20.0),
    "simulation control rate 30 Hz": ({"control_hz", "fps", "expected_fps"}, 30.0),
    "theta_on simulation": ({"theta_on", "PAPER_SIM_THETA_ON"}, 20),
    "camera points": ({"n_camera"}, 600),
    "A1 points, one arm": ({"n_dp3", "a1_points_single"}, 1500),
    "A1 points, two arms": ({"n_dp3", "a1_points_bimanual"}, 2400),
    "camera width": ({"width", "camera_width"}, 424),
    "camera height": ({"height", "camera_height"}, 240),
}
# tuples owned once: the paper's evaluation seeds; the taxel grid (300 tactile points per finger)
TUPLES = {"evaluation seeds": (0, 1, 42), "taxel grid": (20, 15)}
CROP_BOX = ((0.15, -0.45, 0.012), (1.0, 0.45, 0.7))  # the simulator table workspace (world, m)


def _literal(node):
    try:
        return ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return None


def _bindings(tree: ast.AST):
    """(name, literal value, line) of every literal bound to a name in ``tree``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None:
            yield node.target.id, _literal(node.value), node.lineno
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    yield t.id, _literal(node.value), node.lineno
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            args = node.args
            pos = args.posonlyargs + args.args
            for a, d in zip(pos[len(pos) - len(args.defaults):], args.defaults):
                yield a.arg, _literal(d), d.lineno
            for a, d in zip(args.kwonlyargs, args.kw_defaults):
                if d is not None:
                    yield a.arg, _literal(d), d.lineno
        elif isinstance(node, ast.Call):
            for kw in node.keywords:
                if kw.arg is not None:
                    yield kw.arg, _literal(kw.value), kw.value.lineno


def _tree():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield path.relative_to(ROOT), ast.parse(path.read_text(), str(path))


def _same(value, target) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and float(value) == float(target)


@pytest.mark.parametrize("what", list(PAPER_VALUES))
def test_each_paper_value_is_a_literal_in_one_place(what):
    names, value = PAPER_VALUES[what]
    places = [f"{path}:{line} {name}" for path, tree in _tree() for name, lit, line in _bindings(tree)
              if name in names and (_same(lit, value) or (isinstance(lit, str) and _same_str(lit, value)))]
    assert len(places) == 1, f"{what}: expected one owner, found {places}"


def _same_str(text: str, value) -> bool:
    try:
        return float(text) == float(value)
    except ValueError:
        return False


def test_the_crop_box_is_a_literal_in_one_place():
    for corner in CROP_BOX:
        places = [f"{path}:{node.lineno}" for path, tree in _tree() for node in ast.walk(tree)
                  if isinstance(node, ast.Tuple | ast.List) and _literal(node) is not None
                  and len(node.elts) == 3 and all(_same(a, b) for a, b in zip(_literal(node), corner))]
        assert len(places) == 1, f"crop box corner {corner}: expected one owner, found {places}"


@pytest.mark.parametrize("what", list(TUPLES))
def test_each_tuple_is_a_literal_in_one_place(what):
    places = [f"{path}:{node.lineno}" for path, tree in _tree() for node in ast.walk(tree)
              if isinstance(node, ast.Tuple | ast.List) and _literal(node) == TUPLES[what]]
    assert len(places) == 1, f"{what} {TUPLES[what]}: expected one owner, found {places}"


def test_the_owner_scan_finds_a_second_copy(tmp_path):
    """The scan is not vacuous: a function default copying σ is found."""
    tree = ast.parse("def gaussian(points, sigma=0.025):\n    pass\n\nSIGMA: float = 0.025\n")
    found = [(n, v) for n, v, _ in _bindings(tree) if n == "sigma" and _same(v, 0.025)]
    assert found == [("sigma", 0.025)]
    assert [n for n, v, _ in _bindings(tree) if _same(v, 0.025)] == ["sigma", "SIGMA"]
