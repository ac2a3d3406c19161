"""The pages a user reads link to what exists: every relative link in docs/*.md, README.md and bench/README.md
resolves, ``#anchors`` included, by GitHub's heading slugs; and no page or module names the work sitting that
wrote it (history is git's)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md", ROOT / "bench" / "README.md"]

_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
_HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
_CODE_SPAN = re.compile(r"(`+)(.+?)\1")
# [text](target) and ![alt](target), the text may hold one level of brackets; an optional "title" after the target
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def _prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) outside fenced code blocks."""
    out, fence = [], None
    for no, line in enumerate(text.splitlines(), 1):
        m = _FENCE.match(line)
        if m and (fence is None or m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence)):
            fence = m.group(1) if fence is None else None
            continue
        if fence is None:
            out.append((no, line))
    return out


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: its text as rendered, lowercased, punctuation but ``-`` and ``_`` dropped,
    each space a ``-``."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link shows its text
    text = _CODE_SPAN.sub(r"\2", text).replace("*", "")
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of a page's headings (a repeated heading gets -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in _prose_lines(page.read_text()):
        m = _HEADING.match(line)
        if not m:
            continue
        s = slug(m.group(2))
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def broken_links(page: Path) -> list[str]:
    """``page:line: target (why)`` for each relative link of ``page`` that does not resolve."""
    out = []
    for no, line in _prose_lines(page.read_text()):
        for target in _LINK.findall(_CODE_SPAN.sub("", line)):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, flags=re.I):  # http:, https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            where = f"{page.relative_to(ROOT)}:{no}: {target}"
            if not dest.exists():
                out.append(f"{where} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                out.append(f"{where} (no heading with that anchor in {dest.relative_to(ROOT)})")
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path) -> None:
    assert broken_links(page) == []


def test_the_check_finds_a_missing_file_and_a_missing_anchor(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    (tmp_path / "a.md").write_text("# A page\n\n## Learning per hour (`bench/learn.py`)\n\n## Notes\n\n## Notes\n")
    page = tmp_path / "b.md"
    page.write_text(
        "[ok](a.md#learning-per-hour-benchlearnpy) [ok](a.md#notes-1) [ok](#here) [web](https://example.org/x#y)\n"
        "## Here\n```bash\n[not a link](nowhere.md)\n```\n`[code](nowhere.md)`\n"
        "[gone](missing.md) [bad anchor](a.md#learning-per-hour) ![img](images/none.png)\n"
    )
    assert broken_links(page) == [
        "b.md:7: missing.md (no such file)",
        "b.md:7: a.md#learning-per-hour (no heading with that anchor in a.md)",
        "b.md:7: images/none.png (no such file)",
    ]


@pytest.mark.parametrize(
    ("heading", "anchor"),
    [
        ("Learning per hour (`bench/learn.py`)", "learning-per-hour-benchlearnpy"),
        ("On a GPU machine: `make gpu-check`", "on-a-gpu-machine-make-gpu-check"),
        ("bfloat16 (`--amp`) on the same configuration", "bfloat16---amp-on-the-same-configuration"),
        ("The batched learner (`--trainer batched`)", "the-batched-learner---trainer-batched"),
        ("Lifting what the policy is told (`--target`, `--goal-embedding`)",
         "lifting-what-the-policy-is-told---target---goal-embedding"),
        ("Heads: what the **study** found", "heads-what-the-study-found"),
        ("See [train.md](train.md) and snake_case", "see-trainmd-and-snake_case"),
    ],
)  # fmt: skip
def test_anchors_follow_githubs_slug_rules(heading: str, anchor: str) -> None:
    assert slug(heading) == anchor


#: What names a work sitting rather than what the code or the figure is: the sitting, the session of work by its
#: ordinal, a ticket and its number, a file named after one.
DIARY = re.compile(
    r"\bsittings?\b|\b(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|last|next|later"
    r"|earlier|previous) (?:work )?session\b|\bissue[ -]?#?\d+|\bissue \"|\btickets?\b|before19",
    flags=re.I,
)


def test_no_page_or_module_names_the_sitting_that_wrote_it() -> None:
    listed = subprocess.run(["git", "ls-files", "docs", "src", "bench", "scripts", "README.md"], cwd=ROOT,
                            capture_output=True, text=True)  # fmt: skip
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    hits = []
    for rel in listed.stdout.split():
        path = ROOT / rel
        if path.suffix not in {".md", ".py", ".sh", ".toml", ".txt"} or not path.is_file():
            continue
        for no, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if DIARY.search(line):
                hits.append(f"{rel}:{no}: {line.strip()[:100]}")
    assert hits == []
