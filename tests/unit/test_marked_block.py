"""The one writer of generated Markdown blocks (pcatmd_sim.marked_block): what it writes between
the markers, what it reads back, and the generators' ``--check`` main."""

from pathlib import Path

import pytest
from pcatmd_sim.marked_block import MarkedBlock

PLAIN = MarkedBlock("<!-- t: begin -->", "<!-- t: end -->")
FENCED = MarkedBlock("<!-- o: begin -->", "<!-- o: end -->", fence=True)
PAGE = "# Title\n\ntext before\n<!-- t: begin -->\nold row\n<!-- t: end -->\ntext after\n"


@pytest.mark.parametrize("block", [PLAIN, FENCED])
def test_written_block_reads_back_and_leaves_the_rest_of_the_page(block: MarkedBlock) -> None:
    page = f"# Title\n\ntext before\n{block.begin}\nold row\n{block.end}\ntext after\n"
    new = block.replace(page, "| a | b |\n| 1 | 2 |\n\n")
    assert block.read(new) == "| a | b |\n| 1 | 2 |\n"
    head, tail = page.split(block.begin)[0], page.split(block.end)[1]
    assert new.startswith(head + block.begin + "\n") and new.endswith(block.end + tail)
    assert block.replace(new, block.read(new)) == new  # writing what it reads changes nothing


def test_fenced_block_stands_in_a_code_fence_between_the_markers() -> None:
    page = "a\n<!-- o: begin -->\n<!-- o: end -->\nb\n"
    assert FENCED.replace(page, "line\n") == "a\n<!-- o: begin -->\n```\nline\n```\n<!-- o: end -->\nb\n"
    assert PLAIN.replace(PAGE, "row") == PAGE.replace("old row", "row")


def test_end_marker_before_the_begin_is_not_a_block() -> None:
    assert PLAIN.found(PAGE)
    assert not PLAIN.found("<!-- t: end -->\n<!-- t: begin -->\n")
    assert not PLAIN.found("no markers\n")


def test_check_reports_a_stale_block_and_write_makes_it_current(tmp_path: Path, capsys) -> None:
    path = tmp_path / "page.md"
    path.write_text(PAGE, encoding="utf-8")
    assert PLAIN.check_or_write(path, "old row\n", ["--check"]) == 0
    assert PLAIN.check_or_write(path, "new row\n", ["--check"]) == 1
    assert capsys.readouterr().out == "new row\n"  # the fresh block, for the diff
    assert path.read_text(encoding="utf-8") == PAGE  # --check writes nothing
    assert PLAIN.check_or_write(path, "new row\n", []) == 0
    assert path.read_text(encoding="utf-8") == PAGE.replace("old row", "new row")
    assert PLAIN.check_or_write(path, "new row\n", ["--check"]) == 0


def test_page_without_the_markers_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    path = tmp_path / "page.md"
    path.write_text("# no block here\n", encoding="utf-8")
    assert PLAIN.check_or_write(path, "row\n", []) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "<!-- t: begin -->" in err and str(path) in err
    assert path.read_text(encoding="utf-8") == "# no block here\n"
