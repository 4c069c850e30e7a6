"""The house rules that keep kinemimic easy to change: imports point one way, compiled kernels never run stale
machine code from the cache, every command answers ``--help``, robot facts are never silently made up, and
the examples run."""

from __future__ import annotations

import argparse
import ast
import importlib.util
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

from kinemimic.cli import COMMAND_MODULES, build_parser, main
from kinemimic.errors import RobotProfileError
from kinemimic.robot.model import ROBOTS_DIR, RobotModel

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "kinemimic"
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _unit(module: str) -> str:
    """A module's top-level part of the package: a subpackage or a module of its own."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "kinemimic"


def _package_graph() -> dict[str, set[str]]:
    """Which top-level parts import which (every import in the source, deferred ones too)."""
    edges: dict[str, set[str]] = defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        mod = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
                if node.module == "kinemimic":
                    names += [f"kinemimic.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                if name.startswith("kinemimic.") and _unit(name) != _unit(mod):
                    edges[_unit(mod)].add(_unit(name))
    return edges


def test_the_package_graph_has_no_cycles() -> None:
    edges = _package_graph()

    def reach(a: str) -> set[str]:
        seen, todo = set(), [a]
        while todo:
            for b in edges.get(todo.pop(), ()):
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
        return seen

    cycles = sorted({tuple(sorted((a, b))) for a in edges for b in edges[a] if a in reach(b)})
    assert cycles == []


def test_nothing_below_the_runtime_reaches_up() -> None:
    """The flow's stages, the robot and the sinks never import the runtime or the commands; the robot model
    imports only the errors and the data locator."""
    edges = _package_graph()
    for low in ("sources", "retarget", "filters", "balance", "pipeline", "calibration", "sinks", "robot", "sim"):
        assert not edges.get(low, set()) & {"runtime", "commands", "cli"}, (low, edges.get(low))
    assert edges["robot"] <= {"errors", "shared", "_jit"}
    assert not edges["sources"] & {"sinks", "pipeline", "balance", "retarget"}
    assert not edges["sinks"] & {"pipeline", "balance", "sources"}
    users_of_commands = {u for u, vs in edges.items() if "commands" in vs} - {"commands", "cli"}
    assert users_of_commands == set()


def test_a_kernel_changed_in_another_module_is_recompiled(tmp_path: Path) -> None:
    """numba's own cache checks a function against its own file only: a cached kernel that inlines a function
    from another module would keep the old machine code when that module changes. Kernels decorated with
    ``kinemimic._jit.njit`` are stamped with every kernel module's source, so the change is seen."""
    pkg = tmp_path / "kinemimic"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "_jit.py").write_text((PACKAGE / "_jit.py").read_text())
    helper = pkg / "helper.py"
    helper.write_text("from kinemimic._jit import njit\n\n\n@njit(inline='always')\ndef f(x):\n    return 2.0 * x\n")
    (pkg / "user.py").write_text(
        "from kinemimic._jit import njit\nfrom kinemimic.helper import f\n\n\n@njit\ndef g(x):\n    return f(x) + 1.0\n"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)
    script = "from kinemimic.user import g; print(g(1.0))"

    def run() -> str:
        out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        return out.stdout.strip()

    assert run() == "3.0"
    assert list((pkg / "__pycache__").glob("user.g-*.nbi")), "g was not cached on disk"
    assert run() == "3.0"  # from the cache
    helper.write_text(helper.read_text().replace("2.0 * x", "5.0 * x"))
    assert run() == "6.0"


def _command_names() -> list[str]:
    """The subcommands as the parser knows them (one per module in ``COMMAND_MODULES``)."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    names = list(sub.choices)
    assert len(names) == len(COMMAND_MODULES)
    return names


@pytest.mark.parametrize("name", _command_names())
def test_every_command_answers_help(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: kinemimic {name}")
    assert "--help" in out


@pytest.mark.parametrize(
    "key", ["height_m", "backlash_deg", "sole_half_length_m", "sole_half_width_m", "max_velocity_deg_s"]
)
def test_a_profile_without_a_robot_fact_is_an_error_naming_it(key: str, tmp_path: Path) -> None:
    """Robot facts have no code defaults: a profile that leaves one out says which."""
    src = ROBOTS_DIR / "mbot"
    text = (src / "profile.toml").read_text()
    lines = [ln for ln in text.splitlines() if not ln.strip().startswith(f"{key} ")]
    assert len(lines) < len(text.splitlines()), key
    d = tmp_path / "bot"
    d.mkdir()
    for f in src.iterdir():
        if f.suffix == ".xml":
            (d / f.name).write_bytes(f.read_bytes())
    (d / "profile.toml").write_text("\n".join(lines) + "\n")
    with pytest.raises(RobotProfileError) as exc:
        RobotModel.load(str(d / "profile.toml"))
    assert key in str(exc.value) and "\n" not in str(exc.value)


def _example(name: str):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(name.removesuffix(".py"), EXAMPLES / name)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_example_retarget_writes_a_faithful_motion(tmp_path: Path) -> None:
    out = _example("01_retarget_a_recording.py").main(["-o", str(tmp_path / "m.npz")])
    assert (tmp_path / "m.npz").exists() and out["frames"] > 100
    assert out["fidelity_deg"] < 20.0


@pytest.mark.slow
def test_example_physics_check_stands() -> None:
    out = _example("02_check_in_physics.py").main([])
    assert out["fell"] is False and out["com_margin_m"]["p5"] > 0.0


@pytest.mark.slow
def test_example_virtual_robot_decodes_the_loop_s_frames() -> None:
    out = _example("03_drive_the_virtual_robot.py").main(["--seconds", "3"])
    assert out["frames"] > 50 and out["fell"] is False


@pytest.mark.slow
def test_example_record_and_play(tmp_path: Path) -> None:
    out = _example("04_record_and_play.py").main(["-o", str(tmp_path / "take.npz"), "--seconds", "2"])
    assert out["frames"] > 50 and out["reason"] == "end" and out["fell"] is False


def test_the_examples_are_numbered_and_each_has_a_test() -> None:
    names = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert names and all(n[:2].isdigit() and n[2] == "_" for n in names)
    here = Path(__file__).read_text()
    assert all(f'"{n}"' in here for n in names)


def test_the_public_api_resolves_from_the_package_root() -> None:
    import kinemimic

    for name in kinemimic.__all__:
        assert getattr(kinemimic, name) is not None, name
    with pytest.raises(AttributeError):
        kinemimic.no_such_name  # noqa: B018
