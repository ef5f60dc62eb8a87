"""The documentation holds together: every relative link of README.md and docs/*.md resolves to
a file of the repository (and an ``#anchor`` into markdown to one of its headings); no file
points outside the repository to the project's working notes; the README stays a guide (at most
README_MAX_LINES lines, no lab-notebook narration); docs/maths.md keeps the section numbers the
code cites as ``maths §N``. Each checker is also tested on planted bad input, so that it can
fail."""

from __future__ import annotations

import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
README_MAX_LINES = 320

# The sections code comments cite (maths §N), in order, exactly these.
MATHS_SECTIONS = [
    "1. Vehicle (eq 1) and plant",
    "2. What each UAV tracks",
    "3. Error model (eq 2-5)",
    "4. Augmented model and prediction (eq 8-12)",
    "5. Quadratic program (eq 13-18)",
    "6. Dynamic neural network (eq 20-23)",
    "6b. The fast network (the default)",
    "7. Disturbance observer (eq 24-30), discrete time",
    "8. Paper scenario (defaults)",
    "9. What a correct implementation shows",
]

# References to the working notes outside the repository. The words are assembled from parts
# so that this file does not match its own patterns.
_SPEC, _DESIGN, _SHARED, _ISSUE = "SP" + "EC", "DES" + "IGN", r"\.\./" + "shared", "iss" + "ue"
FORBIDDEN_REFERENCE = re.compile(
    rf"{_SHARED}|\b{_SPEC}\b|\b{_DESIGN}\.md\b|(?i:\b{_ISSUE}\s*#?\s*\d+)"
)
# Where no such reference may appear.
SCANNED = [
    "README.md", "CHANGELOG.md", "LICENSE", "Dockerfile", "pyproject.toml",
    "docker-compose.yml", "docker-compose.test.yml", ".ci",
    "docs", "swarm", "agents", "plant", "tests", "bench", "docker", "examples",
]  # fmt: skip
SKIPPED_DIRS = {"__pycache__", "wheels", "target", ".pytest_cache"}
SKIPPED_SUFFIXES = {".png", ".jpg", ".mcap", ".npz", ".rrd", ".whl", ".so", ".pyc", ".nbi", ".nbc"}

# A story of the project's own making: its history belongs in CHANGELOG.md.
STORY = re.compile(
    r"(?i:\b(?:today|yesterday|tried and dropped|earlier (?:session|attempt|run)"
    r"|this session)\b)"
    r"|\b20\d\d-[01]\d-[0-3]\d\b"  # a dated run
    r"|\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}\b"  # a commit hash
)

_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$", re.M)


def _prose(text: str) -> str:
    """Markdown without its fenced code blocks."""
    return _FENCE.sub("", text)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: markup dropped, lower case, punctuation removed (letters,
    digits, '_', '-' and spaces kept), spaces as '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text
    text = re.sub(r"[`*]|<[^>]+>", "", text).strip().lower()
    kept = "".join(
        c for c in text if c in " -_" or unicodedata.category(c)[0] in "LN"
    )  # fmt: skip
    return kept.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every heading's anchor of a markdown text, a repeated one as GitHub numbers it."""
    seen: dict[str, int] = {}
    found = set()
    for _, title in _HEADING.findall(_prose(text)):
        base = slug(title)
        n = seen.get(base, 0)
        seen[base] = n + 1
        found.add(base if n == 0 else f"{base}-{n}")
    return found


def links(text: str) -> list[str]:
    """The targets of a markdown text's links and images, outside code."""
    return _LINK.findall(_CODE_SPAN.sub("", _prose(text)))


def broken_links(path: Path, root: Path = ROOT) -> list[str]:
    """Each relative link of the markdown file ``path`` that does not resolve inside ``root``."""
    problems = []
    for target in links(path.read_text(encoding="utf-8")):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto:, ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path.resolve()
        if not dest.is_relative_to(root.resolve()):
            problems.append(f"{target}: outside the repository")
        elif not dest.exists():
            problems.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text("utf-8")):
            problems.append(f"{target}: no heading #{anchor} in {dest.name}")
    return problems


def _scanned_files(root: Path = ROOT):
    for name in SCANNED:
        top = root / name
        paths = [top] if top.is_file() else sorted(top.rglob("*")) if top.is_dir() else []
        for p in paths:
            rel = p.relative_to(root)
            if not p.is_file() or SKIPPED_DIRS & set(rel.parts) or p.suffix in SKIPPED_SUFFIXES:
                continue
            data = p.read_bytes()
            if b"\0" in data[:8192]:
                continue  # binary
            yield rel, data.decode("utf-8", errors="replace")


def forbidden_references(text: str) -> list[str]:
    return [m.group(0) for m in FORBIDDEN_REFERENCE.finditer(text)]


def story_words(text: str) -> list[str]:
    return [m.group(0) for m in STORY.finditer(text)]


# The repository as it is.


@pytest.mark.parametrize("path", [README, *DOCS], ids=lambda p: p.name)
def test_every_relative_link_resolves(path):
    assert broken_links(path) == []


def test_the_docs_exist():
    names = {p.name for p in DOCS}
    expected = {"maths.md", "paper-corrections.md", "design.md", "performance.md"}
    assert expected | {"reliability.md", "security.md"} <= names
    for name in ("CHANGELOG.md", "LICENSE"):
        assert (ROOT / name).is_file(), name
    assert "Apache License" in (ROOT / "LICENSE").read_text()


def test_no_file_points_to_notes_outside_the_repository():
    hits = {
        str(rel): found for rel, text in _scanned_files() if (found := forbidden_references(text))
    }
    assert hits == {}


def test_the_readme_is_a_guide_not_a_notebook():
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines"


@pytest.mark.parametrize("path", [README, *DOCS], ids=lambda p: p.name)
def test_the_docs_tell_no_story_of_their_making(path):
    assert story_words(path.read_text(encoding="utf-8")) == []


def test_maths_keeps_the_section_numbers_the_code_cites():
    text = (ROOT / "docs" / "maths.md").read_text(encoding="utf-8")
    sections = [t for hashes, t in _HEADING.findall(_prose(text)) if len(hashes) == 2]
    assert sections == [f"{s}" for s in MATHS_SECTIONS]
    numbers = {s.split(".")[0] for s in MATHS_SECTIONS}
    cited = set()
    for _, code in _scanned_files():
        cited.update(re.findall(r"maths §(\d+b?)", code))
    assert cited <= numbers, cited - numbers


def test_code_that_points_into_the_docs_points_at_a_heading():
    # A comment such as `docs/design.md#agent-threads` in swarm/, agents/, plant/, ...
    problems = []
    for rel, text in _scanned_files():
        if rel == Path(__file__).relative_to(ROOT):
            continue  # its planted links below
        for doc, anchor in re.findall(r"\bdocs/([\w.-]+\.md)(?:#([\w-]+))?", text):
            dest = ROOT / "docs" / doc
            if not dest.is_file():
                problems.append(f"{rel}: docs/{doc}: no such file")
            elif anchor and anchor not in anchors(dest.read_text(encoding="utf-8")):
                problems.append(f"{rel}: docs/{doc}#{anchor}: no such heading")
    assert problems == []


# The checkers fail on bad input.


def test_slug_matches_githubs_anchors():
    assert slug("3. Error model (eq 2-5)") == "3-error-model-eq-2-5"
    assert slug("N = 50: the tick is CPU-bound") == "n--50-the-tick-is-cpu-bound"
    assert slug("Where an agent's CPU goes") == "where-an-agents-cpu-goes"
    assert slug("`swarm up` and Zenoh") == "swarm-up-and-zenoh"
    assert anchors("# A\n## A\n```\n# not a heading\n```\n") == {"a", "a-1"}


def test_a_planted_bad_link_is_found(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "other.md").write_text("# Other\n\n## A section\n")
    page = tmp_path / "README.md"
    page.write_text(
        "[ok](docs/other.md) [ok](docs/other.md#a-section) [ok](#top) [web](https://x.org/a)\n"
        "`[in code](missing.md)`\n```\n[in a block](missing.md)\n```\n"
        "[gone](docs/missing.md) [no anchor](docs/other.md#nowhere) ![img](docs/fig.png)\n"
        "[self](#absent) [out](../elsewhere.md)\n\n# Top\n"
    )
    assert broken_links(page, tmp_path) == [
        "docs/missing.md: no such file",
        "docs/other.md#nowhere: no heading #nowhere in other.md",
        "docs/fig.png: no such file",
        "#absent: no heading #absent in README.md",
        "../elsewhere.md: outside the repository",
    ]


def test_planted_references_and_stories_are_found():
    bad = [
        "see " + _SHARED.replace("\\", "") + "/notes",
        _SPEC + ".md wins",
        _SPEC + " §6b",
        "as " + _DESIGN + ".md says",
        _ISSUE + " 3",
        "(" + _ISSUE.capitalize() + " #12)",
    ]
    for text in bad:
        assert forbidden_references(text), text
    for text in ("SOLVER_STATUS_UN" + _SPEC + "IFIED", "docs/design.md", "zenoh#1101"):
        assert not forbidden_references(text), text
    stories = ["as measured " + "today", "tried and " + "dropped", "run on 2026" + "-12-15",
               "at commit " + "39c68c7", "in an earlier " + "session"]  # fmt: skip
    for text in stories:
        assert story_words(text), text
    for text in ("a 500 m circle", "1,197 QPs", "fixed32", "eq 20-23", "1e-6"):
        assert not story_words(text), text
