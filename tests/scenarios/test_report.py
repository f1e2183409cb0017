"""``--report DIR``: one self-contained HTML file (figures embedded) and the same in Markdown."""

from __future__ import annotations

import base64
import re
from html.parser import HTMLParser
from pathlib import Path

import pytest

from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.report.document import Report, plain_line, to_html

pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper"
MODEL = ROOT / "scenarios" / "wood_berry_model.toml"
CHANNELS = {"p11": ("R", "yT"), "p12": ("S", "yT"), "p21": ("R", "yB"), "p22": ("S", "yB")}
PNG = b"\x89PNG\r\n\x1a\n"


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.text, self.external, self.tags = [], [], [], set()

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        a = dict(attrs)
        if tag == "img":
            self.images.append(a)
        for key in ("src", "href"):
            if key in a and not a[key].startswith("data:"):
                self.external.append((tag, a[key]))

    def handle_data(self, data):
        self.text.append(data)


def check_page(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    assert page.images, "no figures"
    for img in page.images:
        head, _, data = img["src"].partition(",")
        assert head == "data:image/png;base64"
        assert base64.b64decode(data, validate=True).startswith(PNG)
        assert img.get("alt")
    assert page.external == [] and not page.tags & {"script", "link", "iframe"}  # opens offline
    return page


def check_channels(text: str) -> None:
    for name, (u, y) in CHANNELS.items():
        assert re.search(rf"{name} \({u} → {y}\)", text), name


def check_markdown(d: Path, n_images: int) -> str:
    md = (d / "report.md").read_text(encoding="utf-8")
    refs = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(refs) == n_images
    for ref in refs:
        assert (d / ref).read_bytes().startswith(PNG)
    return md


def test_plain_language_lines():
    ch = {"input": "S", "output": "yT", "mismatch": True, "gain": "unchanged", "time_constant": "changed"}
    ch |= {"delay": "increased", "sigma": 1}
    assert (
        plain_line("p12", ch) == "p12 (S → yT): mismatch — time constant changed, delay increased by 1 sample"
    )
    ch |= {"gain": "decreased", "time_constant": "unchanged", "delay": "decreased", "sigma": -2}
    assert plain_line("p12", ch) == "p12 (S → yT): mismatch — delay decreased by 2 samples, gain decreased"
    assert plain_line("p11", {"input": "R", "output": "yT", "mismatch": False}) == "p11 (R → yT): no mismatch"


def test_detectability_is_shown_only_when_the_result_has_it():
    doc = {"channels": {"p11": {"input": "R", "output": "yT", "mismatch": False}}, "conclusions": {}}
    for key in (
        "eta",
        "sigma",
        "alpha",
        "beta",
        "I_eta",
        "I_alpha",
        "I_beta",
        "delay",
        "time_constant",
        "gain",
    ):
        doc["channels"]["p11"][key] = 0
    doc |= {"scenario": "s", "method": "m", "seed": 1, "lags": 2}
    rep = Report("t", doc, ["p11 (R → yT): no mismatch"], [], {}, {})
    assert "Detectability" not in to_html(rep)
    rep = Report("t", doc, ["x"], [], {}, {}, detectability={"p11": {"gain": 0.05}})
    assert "Detectability per channel" in to_html(rep) and "0.05" in to_html(rep)


def test_run_report_is_self_contained_and_names_every_channel(tmp_path, capsys):
    d = tmp_path / "r"
    assert main(["run", str(PAPER / "table8.toml"), "--report", str(d)]) == 0
    page = check_page(d / "report.html")
    text = "".join(page.text)
    check_channels(text)
    line = "p12 (S → yT): mismatch — time constant changed, delay increased by 1 sample, gain undetermined"
    assert line in text
    assert "Step responses" in text and "Markov parameters" in text and "Signals used" in text
    assert "Versions" in text and "mpm-testbed" in text and "seed" in text
    assert len(page.images) == 3
    md = check_markdown(d, 3)
    check_channels(md)


def test_diagnose_report_has_the_refit(tmp_path, capsys):
    csv = tmp_path / "t8.csv"
    assert main(["simulate", str(PAPER / "table8.toml"), "--out", str(csv)]) == 0
    d = tmp_path / "r"
    assert main(["diagnose", "--data", str(csv), "--model", str(MODEL), "--report", str(d)]) == 0
    page = check_page(d / "report.html")
    text = "".join(page.text)
    check_channels(text)
    assert "refit: p12 (S→yT)" in text and "rows used" in text
    check_markdown(d, 3)


def test_montecarlo_report(tmp_path, capsys):
    small = str(ROOT / "tests" / "data" / "mc_small.toml")
    d = tmp_path / "r"
    argv = [
        "montecarlo",
        small,
        "--runs",
        "2",
        "--workers",
        "0",
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    ]
    assert main([*argv, "--report", str(d)]) == 0
    page = check_page(d / "report.html")
    text = "".join(page.text)
    assert "Rates of" in text and all(c in text for c in CHANNELS)
    check_markdown(d, len(page.images))


def test_report_without_matplotlib_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    import mpm_testbed.scenarios.report.plots as plots

    monkeypatch.setattr(plots, "have_matplotlib", lambda: False)
    assert main(["run", str(PAPER / "table3.toml"), "--report", str(tmp_path / "r")]) == 2
    assert "--report needs matplotlib" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
