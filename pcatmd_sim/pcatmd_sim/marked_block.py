"""A generated block of a Markdown page: the text between two HTML-comment markers that a
generator writes (``pcatmd study tall``, ``scripts/readme_first_output.py``,
``scripts/seven_records_table.py``) and a test holds to what the generator makes now.

One writer for every such block: the markers stay where the page has them, everything between
them is replaced, nothing outside them changes. A block is its lines, each ending in a newline;
a fenced block (``fence=True``) stands in a Markdown code fence between the markers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

FENCE = "```"


class MarkerError(ValueError):
    """The page lacks a block's begin or end marker."""


@dataclass(frozen=True)
class MarkedBlock:
    """The block between ``begin`` and the first ``end`` after it.

    Attributes:
        begin: the begin marker, a whole line of the page (an HTML comment naming the generator).
        end: the end marker.
        fence: the block stands in a ``` code fence (output shown verbatim).
    """

    begin: str
    end: str
    fence: bool = False

    def found(self, page: str) -> bool:
        """Whether ``page`` has both markers, the end after the begin."""
        a = page.find(self.begin)
        return a >= 0 and page.find(self.end, a + len(self.begin)) >= 0

    def _split(self, page: str) -> tuple[str, str, str]:
        if not self.found(page):
            raise MarkerError(f"no block between the markers {self.begin!r} and {self.end!r}")
        head, rest = page.split(self.begin, 1)
        body, tail = rest.split(self.end, 1)
        return head, body, tail

    def read(self, page: str) -> str:
        """The block as it stands in ``page``: markers and fence dropped, one final newline."""
        body = self._split(page)[1].strip("\n")
        if self.fence:
            body = body.removeprefix(FENCE).removesuffix(FENCE).strip("\n")
        return body + "\n"

    def replace(self, page: str, block: str) -> str:
        """``page`` with ``block`` between the markers (its trailing white space dropped)."""
        head, _, tail = self._split(page)
        text = f"{FENCE}\n{block.rstrip()}\n{FENCE}" if self.fence else block.rstrip()
        return f"{head}{self.begin}\n{text}\n{self.end}{tail}"

    def check_or_write(self, path: Path, block: str, argv: Sequence[str]) -> int:
        """A generator's main: with ``--check`` in ``argv``, 0 where ``path``'s block is
        ``block``, else print ``block`` and return 1; without it, write ``block`` into ``path``
        and return 0. A page without the markers: one line on stderr, 2."""
        import sys

        page = path.read_text(encoding="utf-8")
        try:
            if "--check" in argv:
                same = self.read(page) == block
                if not same:
                    print(block, end="")
                return 0 if same else 1
            path.write_text(self.replace(page, block), encoding="utf-8")
        except MarkerError as e:
            print(f"{path}: {e}", file=sys.stderr)
            return 2
        return 0
