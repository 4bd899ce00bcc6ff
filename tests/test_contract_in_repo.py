"""The contract (docs/CONVENTIONS.md) is in the repository: every reference to it resolves in a clone."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONTRACT = ROOT / "docs" / "CONVENTIONS.md"


def _texts():
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "pointdata").rglob("*.py")),
              *sorted((ROOT / "tests").glob("*.py"))]:
        if p != CONTRACT and p != Path(__file__).resolve():
            yield p, p.read_text(encoding="utf-8")


def test_no_reference_leaves_the_repository():
    outside = [f"{p.relative_to(ROOT)}:{i}" for p, text in _texts() for i, line in enumerate(text.splitlines(), 1)
               if "shared/CONVENTIONS" in line]
    assert outside == []


def test_markdown_links_to_the_contract_resolve():
    links = [(p, target) for p, text in _texts() if p.suffix == ".md"
             for target in re.findall(r"\]\(([^)#]*CONVENTIONS\.md)[^)]*\)", text)]
    assert links, "README and docs link the contract"
    for p, target in links:
        assert (p.parent / target).resolve() == CONTRACT, f"{p.relative_to(ROOT)} links {target}"


def test_named_sections_exist():
    headings = [h.strip() for h in re.findall(r"^#+ (.+)$", CONTRACT.read_text(encoding="utf-8"), re.M)]
    named = {m for _, text in _texts() for m in re.findall(r'CONVENTIONS(?:\.md)?\]?(?:\([^)]*\))?,? \(?"([^"]+)"', text)}
    assert {"Time alignment", "Images"} <= named  # the references this test reads are found
    for name in named:
        assert any(h.startswith(name) for h in headings), f"docs/CONVENTIONS.md has no section {name!r}"
