"""The composition layer: `lockup demo` lives above the rig, the simulation and the review."""

import argparse
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_demo_is_registered_by_the_composition_layer_only():
    from rig.cli import register as rig_register
    from twin.cli import register

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    register(sub)
    args = parser.parse_args(["demo", "--runs", "2", "--speedup", "4"])
    assert args.runs == 2 and args.speedup == 4.0
    from twin.cli import demo

    assert args.handler is demo
    rig_only = argparse.ArgumentParser().add_subparsers(dest="command")
    rig_register(rig_only)
    assert "demo" not in rig_only.choices


def test_no_hardware_module_imports_the_analysis():
    for path in (ROOT / "rig").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            assert not any(n == "analysis" or n.startswith("analysis.") for n in names), path


def test_the_entry_point_is_declared():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'twin = "twin.cli:register"' in text
    assert '"twin*"' in text
