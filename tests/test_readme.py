"""The README's quick start and parameter table stay true."""

import re
from pathlib import Path

from shared.settings import settings_markdown

README = Path(__file__).resolve().parents[1] / "README.md"


def test_quick_start_is_exactly_the_two_commands():
    text = README.read_text(encoding="utf-8")
    m = re.search(r"## Quick start\s*```\s*(.*?)```", text, re.S)
    assert m, "README has no quick start code block"
    assert m.group(1).split("\n")[:2] == ["make demo", "make test"]
    assert [ln for ln in m.group(1).splitlines() if ln.strip()] == ["make demo", "make test"]


def test_parameter_table_matches_settings():
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- settings:begin.*?-->\n(.*?)<!-- settings:end -->", text, re.S)
    assert m, "README lacks the generated parameter table markers"
    assert m.group(1).strip() == settings_markdown().strip(), "regenerate with: python -m tests.test_readme"


def regenerate() -> None:
    text = README.read_text(encoding="utf-8")
    new = re.sub(r"(<!-- settings:begin.*?-->\n).*?(<!-- settings:end -->)",
                 lambda m: m.group(1) + settings_markdown() + "\n" + m.group(2), text, flags=re.S)  # fmt: skip
    README.write_text(new, encoding="utf-8")


if __name__ == "__main__":
    regenerate()
