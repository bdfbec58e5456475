"""The package's shape: the library holds only the library, modules and functions stay small,
and a plain (non-editable) install carries everything the commands need."""

import ast
import os
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
LIBRARY = sorted((ROOT / "repair_jax").rglob("*.py"))
MAX_MODULE_LINES = 600  # issue 11: "none is over 600 lines" (the aim is about 500)
MAX_FUNCTION_LINES = 80


def _tree(path):
    return ast.parse(path.read_text(), filename=str(path))


def _imported_modules(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module


def test_the_library_finds_its_modules():
    names = {p.relative_to(ROOT).as_posix() for p in LIBRARY}
    assert "repair_jax/objects.py" in names and "repair_jax/repair/inference.py" in names


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_library_module_imports_no_experiment_or_benchmark(path):
    wrong = [
        m
        for m in _imported_modules(_tree(path))
        if m.split(".")[0] in ("experiments", "benchmarks")
    ]
    assert wrong == [], f"{path.name} imports {wrong}"


def _code_lines(node) -> int:
    """Lines of a function without its docstring (documentation is not what makes a function
    hard to hold in one's head)."""
    body = node.body
    if (
        body
        and isinstance(body[0], ast.Expr)
        and isinstance(getattr(body[0], "value", None), ast.Constant)
    ):
        doc = body[0].end_lineno - body[0].lineno + 1
    else:
        doc = 0
    return node.end_lineno - node.lineno + 1 - doc


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_library_module_and_function_sizes(path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_MODULE_LINES, f"{path.name}: {lines} lines"
    long = [
        f"{n.name} ({_code_lines(n)} lines)"
        for n in ast.walk(_tree(path))
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
        and _code_lines(n) > MAX_FUNCTION_LINES
    ]
    assert long == [], f"{path.name}: {long}"


def test_code_lines_leave_out_the_docstring():
    (fn,) = ast.parse('def f():\n    """doc\n\n    more"""\n    return 1\n').body
    assert _code_lines(fn) == 2


def test_the_import_checker_sees_a_wrong_arrow():
    # negative control for the check above
    tree = ast.parse("import os\nfrom experiments.repair import run\n")
    assert "experiments.repair" in list(_imported_modules(tree))


@pytest.mark.slow
def test_non_editable_install_runs_the_commands_from_another_folder(tmp_path):
    """A wheel of the project (no deps: they are this environment's) installed into a fresh folder
    runs ``python -m experiments.repair --help`` and finds the shipped checkpoints, from a folder
    that is not the repository."""
    wheels, target, source = tmp_path / "wheels", tmp_path / "site", tmp_path / "source"
    # build from a copy: setuptools writes build/ beside the sources
    skip = shutil.ignore_patterns(".git", "build", "results", "cache", "*.egg-info", "__pycache__")
    shutil.copytree(ROOT, source, ignore=skip)
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(wheels),
            str(source),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheels.glob("repair_jax-*.whl")
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    for command in (
        ["-m", "experiments.repair", "--help"],
        ["-m", "experiments.box_ablation", "--help"],
        [
            "-c",
            "import benchmarks.roofline, experiments.ood_classification, experiments.segmentation",
        ],
        [
            "-c",
            "import repair_jax; from repair_jax.repair import shipped; "
            "assert shipped.check_set_path('chair', 4096).is_file(); "
            "print(repair_jax.__file__, repair_jax.available_checkpoints())",
        ],
    ):
        out = subprocess.run(
            [sys.executable, *command], cwd=elsewhere, env=env, capture_output=True, text=True
        )
        assert out.returncode == 0, (command, out.stderr[-2000:])
    assert str(target) in out.stdout and "chairs" in out.stdout, out.stdout
