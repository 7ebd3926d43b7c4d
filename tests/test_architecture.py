"""The import stairs (docs/design.md, "Architecture"): no cycles, no import down the wrong way,
controllers free of Gymnasium and MuJoCo, no source file over 500 lines (a module that grows past
it holds two concepts and splits by concept) and no function body over 60 (ruff's C901, PLR0915
and PLR0917 limit branches, statements and positional parameters; this limits length)."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "wipcart"
# Floor of each top-level part of the package; a module may import lower floors and its own
# package. The root __init__ (registration, public names) is the package's face: nothing in
# the package imports it.
FLOORS = {
    "core": 0,
    "envs": 1,
    "baselines": 1,
    "evaluation": 2,
    "calibration": 3,
    "agents": 4,
    "experiments": 5,
    "cli": 6,
    "__main__": 7,
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in ROOT.rglob("*.py")}


def _absolute(path: Path, node: ast.ImportFrom) -> str | None:
    """The absolute module of a ``from ... import``, relative ones ("from ..envs") resolved."""
    if node.level == 0:
        return node.module
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]  # a module's "." is its package
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path) -> set[str]:
    """Every wipcart module ``path`` imports, at the top or inside functions."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "wipcart"}
        elif isinstance(node, ast.ImportFrom) and (module := _absolute(path, node)):
            if module.split(".")[0] == "wipcart":
                # "from wipcart.envs import params" imports the module wipcart.envs.params.
                for alias in node.names:
                    sub = f"{module}.{alias.name}"
                    found.add(sub if sub in MODULES else module)
    return found


def test_relative_imports_resolve_as_python_does():
    # In wipcart/baselines/lqr.py, "from ..experiments import harness" is the harness.
    lqr = ROOT / "baselines" / "lqr.py"
    node = ast.parse("from ..experiments import harness").body[0]
    assert _absolute(lqr, node) == "wipcart.experiments"
    node = ast.parse("from . import observer").body[0]
    assert _absolute(ROOT / "baselines" / "__init__.py", node) == "wipcart.baselines"
    assert _absolute(lqr, node) == "wipcart.baselines"


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def _part(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_every_part_has_a_floor():
    assert {_part(m) for m in GRAPH} - {None} == set(FLOORS)


def test_no_import_runs_down_the_stairs_the_wrong_way():
    wrong = []
    for module, imported in GRAPH.items():
        here = _part(module)
        if here is None:
            continue  # the root __init__ may import what it registers and exports
        for target in imported:
            there = _part(target)
            if there is None:
                wrong.append(f"{module} imports the package root {target}")
            elif there != here and FLOORS[there] >= FLOORS[here]:
                wrong.append(f"{module} (floor {FLOORS[here]}) imports {target} ({FLOORS[there]})")
    assert not wrong, "\n".join(sorted(wrong))


# Inside wipcart.experiments the rooms have floors too: statistics at the bottom, the
# benchmark on them, what runs benchmarks (the paper's reproduction, sweeps, throughput)
# above, none importing another of its floor, and the physics study, which also measures
# throughput, on top.
EXPERIMENT_FLOORS = {
    "stats": 0,
    "benchmark": 1,
    "paper": 2,
    "sweeps": 2,
    "throughput": 2,
    "physics": 3,
}


def _room(module: str) -> str | None:
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "experiments" else None


def test_every_experiments_module_sits_in_a_room_with_a_floor():
    rooms = {_room(m) for m in GRAPH if _part(m) == "experiments"}
    assert rooms - {None} == set(EXPERIMENT_FLOORS)
    assert [m for m in GRAPH if _part(m) == "experiments" and _room(m) is None] == [
        "wipcart.experiments"
    ]  # only the package's map, no module outside a room


def test_no_experiments_import_runs_between_rooms_the_wrong_way():
    wrong = []
    for module, imported in GRAPH.items():
        here = _room(module)
        for target in imported:
            there = _room(target)
            if here and there and there != here:
                if EXPERIMENT_FLOORS[there] >= EXPERIMENT_FLOORS[here]:
                    wrong.append(f"{module} imports {target}")
    assert not wrong, "\n".join(sorted(wrong))


def test_no_import_cycle_between_modules():
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done

    def visit(module: str, stack: list[str]) -> None:
        state[module] = 1
        for target in sorted(GRAPH.get(module, ())):
            if target == module or target not in GRAPH:
                continue
            if state.get(target) == 1:
                cycle = [*stack[stack.index(target) :], target] if target in stack else [target]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if target not in state:
                visit(target, [*stack, target])
        state[module] = 2

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])


def test_no_source_file_is_over_500_lines():
    long = {
        str(p.relative_to(ROOT)): n
        for p in ROOT.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > 500
    }
    assert not long


# The MJCF template: one f-string of the scene, an XML element per line.
LONG_BODIES_ALLOWED = {("wipcart/envs/model.py", "scene_xml")}


def test_no_function_body_is_over_60_lines():
    long = {}
    for p in ROOT.rglob("*.py"):
        for node in ast.walk(ast.parse(p.read_text())):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            body = node.body
            if ast.get_docstring(node) is not None:  # the docstring is the manual, not code
                body = body[1:]
            where = (str(p.relative_to(ROOT.parent)), node.name)
            if (
                body
                and node.end_lineno - body[0].lineno + 1 > 60
                and where not in LONG_BODIES_ALLOWED
            ):
                long[where] = node.end_lineno - body[0].lineno + 1
    assert not long


def test_baselines_run_on_arrays_without_gymnasium_or_mujoco():
    code = textwrap.dedent(
        """
        import sys
        for blocked in ("gymnasium", "mujoco"):
            sys.modules[blocked] = None  # any import of them now raises ImportError
        import numpy as np
        from wipcart.baselines import VARIANTS, make
        from wipcart.envs.params import nominal

        params = nominal()
        obs = np.zeros(9)
        obs[0] = 0.02  # leaning forward: the controllers must drive the wheel forward
        for name in VARIANTS:
            c = make(name, params=params, dt=0.01, env_id="wipcart/PushCartRamp-v1")
            torques = [c.torque(obs) for _ in range(50)]
            assert all(np.isfinite(torques)) and torques[0] > 0, (name, torques[:3])
        print(sorted(VARIANTS))
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "lqr_dob_ff" in done.stdout


def test_loading_a_saved_policy_does_not_import_the_training_stack():
    code = textwrap.dedent(
        """
        import sys
        import gymnasium as gym
        import numpy as np
        from wipcart.agents.policies import LearnedPolicy, pretrained_path

        env = gym.make("wipcart/PushCartRamp-v1")
        path = pretrained_path("wipcart/PushCartRamp-v1", "residual_pretrained")
        policy = LearnedPolicy.load(path, env)
        obs, _ = env.reset(seed=0)
        assert np.isfinite(policy(obs)).all()
        print(sorted(m for m in sys.modules if m.startswith("wipcart.agents")))
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = eval(done.stdout.splitlines()[-1])  # a printed list of module names
    assert "wipcart.agents.residual" in loaded  # the policy was really built
    assert not {
        "wipcart.agents.training",
        "wipcart.agents.callbacks",
        "wipcart.agents.config",
    } & set(loaded)
