"""docs/RESULTS.md is written by the commands (``--docs``), section by section."""

from experiments import evaluate as E
from experiments.cli import build_parser


def test_write_docs_replaces_its_own_section_and_keeps_the_others(tmp_path):
    fig = tmp_path / "fig.png"
    fig.write_bytes(b"png")
    docs = tmp_path / "docs"
    docs.mkdir()
    path = E.write_docs(docs, "fourws compare", "Curve", "| a |\n|---|\n| 1 |\n", [fig])
    assert path == docs / "RESULTS.md"
    assert (docs / "fig.png").read_bytes() == b"png"
    E.write_docs(docs, "fourws lanechange", "Lane change", "| b |\n|---|\n| 2 |")
    E.write_docs(docs, "fourws compare", "Curve", "| a |\n|---|\n| 3 |")
    text = path.read_text()
    assert text.startswith(E.RESULTS_HEAD)
    assert "| 1 |" not in text and "| 3 |" in text and "| 2 |" in text
    assert text.count("## Curve") == 1 and text.count("## Lane change") == 1
    assert text.index("## Curve") < text.index("## Lane change")  # replaced in place
    assert f"Written by `fourws compare --docs {docs}` on {E.cpu_name()} (" in text
    assert text.endswith("<!-- written by fourws lanechange: end -->\n")


def test_compare_and_lanechange_take_docs():
    p = build_parser()
    assert p.parse_args(["compare", "--docs", "docs"]).docs == "docs"
    assert p.parse_args(["lanechange", "--docs", "docs"]).docs == "docs"
    assert p.parse_args(["compare"]).docs is None

