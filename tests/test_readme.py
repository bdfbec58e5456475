"""The README's Python examples run as written."""

import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_examples_that_compile():
    assert len(BLOCKS) >= 2
    for index, block in enumerate(BLOCKS):  # a syntax error fails here, without running
        compile(block, f"README.md example {index}", "exec")


@pytest.mark.slow  # end to end: Sinkhorn on 32 x 1024 points, a shipped checkpoint repairing
@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index):
    exec(compile(BLOCKS[index], f"README.md example {index}", "exec"), {})
