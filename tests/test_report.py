"""The report renders the same content to Markdown and HTML."""

import math

from eha_design.report import Report, fmt


def test_fmt_special_values():
    assert fmt(math.inf) == "∞"
    assert fmt(None) == "–"
    assert fmt(0.000123456) == "0.000123"
    assert fmt(True) == "yes"


def test_markdown_and_html_carry_the_same_table(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    png = tmp_path / "fig.png"
    fig.savefig(png)
    plt.close(fig)
    doc = Report("T").heading("H").table(["a", "b|c"], [[1.23456, "x"]]).figure(png, "cap")
    md, ht = doc.write(tmp_path)
    text = md.read_text()
    assert "| a | b\\|c |" in text and "| 1.23 | x |" in text and "](fig.png)" in text
    page = ht.read_text()
    assert "<td class=num>1.23</td>" in page and "<td>x</td>" in page  # numbers right-aligned
    assert "data:image/png;base64," in page
