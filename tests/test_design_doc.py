"""Every ``docs/design.md §N`` citation in the code names a section that exists in docs/design.md
(citations like ``§10, §11`` count each number), and no citation points at a file that is not in the
repository (the old ``DESIGN.md``)."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CITATION = re.compile(r"docs/design\.md((?:[ ,]*(?:and )?§\s?\d+)+)")


def _sources():
    for folder in ("warpwave", "kernels", "tests", "bench", "tools"):
        yield from sorted((ROOT / folder).rglob("*.py"))


def _sections():
    text = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    return {int(n) for n in re.findall(r"^## (\d+)\. ", text, flags=re.M)}


def test_design_doc_has_sections_1_to_11():
    assert _sections() >= set(range(1, 12))


def test_every_citation_names_an_existing_section():
    sections = _sections()
    cited, missing, stale = 0, [], []
    for path in _sources():
        text = path.read_text(encoding="utf-8")
        for m in CITATION.finditer(text):
            for n in re.findall(r"§\s?(\d+)", m.group(1)):
                cited += 1
                if int(n) not in sections:
                    missing.append(f"{path.relative_to(ROOT)}: §{n}")
        if path.name != "test_design_doc.py":
            stale += [f"{path.relative_to(ROOT)}" for _ in re.finditer(r"(?<![/\w])DESIGN(\.md)?\b", text)]
    assert cited >= 14, f"only {cited} citations found: is the pattern still matching the docstrings?"
    assert not missing, f"citations of sections that docs/design.md does not have: {missing}"
    assert not stale, f"citations of DESIGN.md (not in the repository; use docs/design.md §N): {stale}"
