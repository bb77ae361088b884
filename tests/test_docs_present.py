"""The documentation describes the software as it is: no development history in docs/*.md,
README.md and benchmarks/README.md (no session, round or call numbers of development, no dates of
development, no commit hashes, no "issue N" in place of the requirement), and no file of the
repository points outside it ("../shared")."""

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md", ROOT / "benchmarks" / "README.md"]

_ORDINAL = r"(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth|\d+(?:st|nd|rd|th))"
#: (what, pattern) of each kind of history. Case-insensitive.
HISTORY = [
    ("session/round/call number", re.compile(r"\b(?:session|round|call)s?\s+\d+", re.I)),
    ("ordinal session/round", re.compile(rf"\b{_ORDINAL}\s+(?:session|round)\b", re.I)),
    ("issue number", re.compile(r"\bissues?\s+\d+", re.I)),
    ("date", re.compile(r"\b(?:19|20)\d{2}-\d{2}-\d{2}\b")),
    # 7-40 hex digits standing alone, with at least one letter a-f and one digit (not a hex colour
    # "#a0b0c0", which has 6, and not a number)
    ("commit hash", re.compile(r"(?<![#\w.-])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}(?![\w-])")),
    ("superseded", re.compile(r"\bsuperseded\b", re.I)),
]


def history(text):
    """(kind, line number, match) of every piece of development history in ``text``."""
    found = []
    for n, line in enumerate(text.splitlines(), 1):
        for what, pattern in HISTORY:
            found += [(what, n, m.group(0)) for m in pattern.finditer(line)]
    return found


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_hold_no_development_history(path):
    assert history(path.read_text()) == [], f"{path.relative_to(ROOT)}: development history"


def test_the_patterns_find_history_and_leave_numbers_alone():
    assert sorted(h[0] for h in history("in the fifth session (call 13, commit 6a3e680), 2026-12-12")) \
        == ["commit hash", "date", "ordinal session/round", "session/round/call number"]
    assert sorted(h[0] for h in history("issue 8's target; round 3")) == ["issue number", "session/round/call number"]
    assert history("colour #a1b2c3d4, 1.5e-10, 0x1f, 1234567 steps, cafebabe, h100_session.sh") == []


def _tracked_text_files():
    names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True)
    for name in names.stdout.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary
        yield name, data


def test_no_file_points_outside_the_repository():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    outside = [name for name, data in _tracked_text_files()
               if b"../shared" in data and name != "tests/test_docs_present.py"]
    assert outside == []
