"""docs/testing-against-the-bus.md (the README section "Testing against the bus") shows the example test
byte for byte: the file the CI runs (tests/examples/test_custom_driver.py)."""

import re

from tests.factories import REPO

DOC = REPO / "docs" / "testing-against-the-bus.md"


def example_blocks(text: str) -> dict[str, str]:
    """``<!-- example: path -->`` followed by a fenced python block → {path: the block's text}."""
    return {m.group(1): m.group(2) for m in re.finditer(r"<!-- example: (\S+) -->\n```python\n(.*?)^```$", text, re.S | re.M)}


def test_the_documented_example_is_the_file_ci_runs():
    blocks = example_blocks(DOC.read_text(encoding="utf-8"))
    assert list(blocks) == ["tests/examples/test_custom_driver.py"]
    for path, code in blocks.items():
        assert code == (REPO / path).read_text(encoding="utf-8"), f"{DOC.name}: the example differs from {path}"


def test_the_readme_section_when_present_is_the_doc():
    """The lead pastes the doc into README.md; once there, it must stay the same text."""
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    doc = DOC.read_text(encoding="utf-8")
    if "## Testing against the bus" in readme:
        assert doc in readme, "README.md's 'Testing against the bus' differs from docs/testing-against-the-bus.md"
    else:
        assert doc.startswith("## Testing against the bus\n")
