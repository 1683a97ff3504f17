"""The README is the product page: it fits on a page, its topic table is the contract itself,
and no tracked file speaks of how the project was made instead of what it is."""

from __future__ import annotations

import re
import subprocess

from repo_paths import REPO

from msg_defs.contract_table import contract_markdown

ROOT = REPO
README = ROOT / "README.md"
MAX_README_LINES = 300
# The words of a development process, each spelt in pieces so that this file does not match
# itself: a work period, a ticket number, the design documents, a script meant to be thrown
# away.
PROCESS_WORDS = re.compile("|".join((
    r"\bsess" r"ions?\b", r"iss" r"ue [0-9]", r"SP" r"EC\.md", r"ST" r"ACK\.md", r"SP" r"EC §",
    r"throw" r"-away")), re.IGNORECASE)
# Where one of the words names something else in a third-party API, by exact string.
ALLOWED: tuple[str, ...] = ()


def test_the_readme_fits_on_a_page():
    assert len(README.read_text().splitlines()) <= MAX_README_LINES


def test_the_readme_topic_table_is_the_contract():
    text = README.read_text()
    block = text.split("<!-- contract:begin -->\n", 1)[1].split("<!-- contract:end -->", 1)[0]
    assert block == contract_markdown(), "README's topic table is stale: paste `efe-glean contract`"


def test_no_tracked_file_speaks_of_how_it_was_made():
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    found = []
    for name in files:
        try:
            text = (ROOT / name).read_text()
        except (UnicodeDecodeError, OSError):  # binary files (models, figures)
            continue
        for number, line in enumerate(text.splitlines(), 1):
            stripped = line
            for allowed in ALLOWED:
                stripped = stripped.replace(allowed, "")
            if PROCESS_WORDS.search(stripped):
                found.append(f"{name}:{number}: {line.strip()}")
    assert not found, "\n".join(found)
