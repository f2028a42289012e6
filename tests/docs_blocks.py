"""The docs' fenced blocks, for the tests that run them."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def blocks(page: str, lang: str) -> list[str]:
    """The fenced blocks of one language on a docs page (or README.md), in order."""
    path = ROOT / page if page == "README.md" else DOCS / page
    return re.findall(rf"^```{lang}\n(.*?)^```", path.read_text(), re.S | re.M)


def python_blocks(page: str) -> list[str]:
    return blocks(page, "python")
