"""The README's Reliability table is checked against the fault-injection tests: every row names
tests that exist in tests/reliability/, and no row's behaviour is one the issue rules out."""

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[2]
BAD_VERDICTS = ("silent wrong", "stuck", "race")


def reliability_rows(text: str) -> list[tuple[str, str, list[str]]]:
    """``(case, behaviour, [test node ids])`` of every row of the table under "## Reliability"."""
    section = text.split("\n## Reliability", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or set(cells[0]) <= set("- ") or cells[0] == "case":
            continue
        rows.append((cells[0], cells[1], re.findall(r"tests/[\w/]+\.py::\w+", cells[2])))
    return rows


def _defined_tests(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}


def test_every_row_names_existing_fault_tests_and_no_ruled_out_verdict():
    rows = reliability_rows((ROOT / "README.md").read_text())
    assert len(rows) >= 15, f"only {len(rows)} rows"
    for case, behaviour, tests in rows:
        assert tests, f"row {case!r} names no test"
        assert not any(v in behaviour.lower() for v in BAD_VERDICTS), (case, behaviour)
        for node in tests:
            file, name = node.split("::")
            assert file.startswith("tests/reliability/"), node
            assert name in _defined_tests(ROOT / file), f"{node} (row {case!r}) does not exist"


def test_the_parser_reads_a_row_and_sees_a_missing_test():
    text = (
        "x\n## Reliability\n\n| case | behaviour now | test |\n| --- | --- | --- |\n"
        "| a | clear error | `tests/reliability/test_readme_table.py::nope` |\n## Next\n"
    )
    ((case, behaviour, tests),) = reliability_rows(text)
    assert (case, behaviour) == ("a", "clear error")
    assert tests == ["tests/reliability/test_readme_table.py::nope"]
    assert "nope" not in _defined_tests(pathlib.Path(__file__))
