"""The one report shape (mgdispatch.report.render): a Page rendered as Markdown and HTML."""
from __future__ import annotations

import re

import pytest

from mgdispatch.report.render import Figure, Page, Section, page_html, page_markdown
from mgdispatch.report.tables import Col, Table

PNG = b"\\x89PNG\\r\\n\\x1a\\n"


def page(caption: str) -> Page:
    table = Table("t", "A table", [Col("item"), Col("value", ".3f")], [["x", 1.0]])
    return Page("Title <b>", "Intro & more", (Section("Shown", (table,), (Figure("f.png", caption, "f"),)),
                                              Section("Empty")), "mgdispatch sweep", ("report.md", "rows/"))


@pytest.mark.parametrize("caption", ["nadir against step [%", "a ] b", "](x) ![y]"])
def test_a_caption_with_brackets_stays_an_image_with_its_text(caption):
    """A figure's caption (an axis name from the workbook) is the image's alt text in report.md: a lone
    bracket must neither end it nor make a link (a review found "]" breaking the image)."""
    from markdown_it import MarkdownIt

    html = MarkdownIt("commonmark").render(page_markdown(page(caption)))
    imgs = re.findall(r'<img src="figures/f.png" alt="([^"]*)"', html)
    assert len(imgs) == 1 and "<a " not in html
    unescaped = imgs[0].replace("&amp;", "&").replace("&#91;", "[").replace("&#93;", "]")
    assert unescaped.replace("&lt;", "<").replace("&gt;", ">") == caption


def test_empty_sections_are_left_out_and_text_is_escaped_in_both():
    md, html = page_markdown(page("c")), page_html(page("c"), {"f.png": PNG})
    assert "## Shown" in md and "Empty" not in md and "<h2>Empty</h2>" not in html
    assert "Title &lt;b&gt;" in html and "<b>" not in html and "Intro &amp; more" in html
    assert "(<code>mgdispatch sweep</code>). Files beside this one: report.md, rows/, figures/." in html
    assert "Files beside this one: report.md, rows/.</p>" in page_html(Page("T", "I", (), "x", ("report.md", "rows/")), {})
