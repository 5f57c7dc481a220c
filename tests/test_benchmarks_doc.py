"""BENCHMARKS.md is what its committed JSON says: every table is a marked block, each block
equals its re-rendering (``jaxsim bench --report BENCHMARKS.md``) from the JSON it names,
and the re-rendering command rewrites a stale block and refuses bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from jaxsim.bench import markdown
from jaxsim.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "BENCHMARKS.md"


def test_every_table_of_benchmarks_md_is_rendered_from_its_json():
    text = DOC.read_text()
    found = markdown.blocks(text)
    assert found, "BENCHMARKS.md has no marked tables"
    for renderer, paths, body in found:
        assert renderer in markdown.RENDERERS
        for p in paths:
            assert (ROOT / p).is_file(), p
        assert body == markdown.render(renderer, paths, ROOT) + "\n", (
            f"the {renderer} table of {paths} differs from its JSON: run "
            f"`python -m jaxsim bench --report BENCHMARKS.md`")
    outside = markdown.BLOCK.sub("", text)
    stray = [ln for ln in outside.splitlines() if ln.startswith("|")]
    assert not stray, f"a table of BENCHMARKS.md is not rendered from JSON: {stray[0]!r}"


def test_report_rewrites_a_stale_block_in_place(tmp_path, monkeypatch, capsys):
    from jaxsim.cli import main

    src = ROOT / "experiments/results/cpu/standing.json"
    (tmp_path / "r").mkdir()
    shutil.copy(src, tmp_path / "r/standing.json")
    doc = tmp_path / "doc.md"
    doc.write_text("# t\n\n<!-- table: standing r/standing.json -->\n| stale |\n"
                   "<!-- end table -->\n\nafter\n")
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--report", "doc.md"]) == 0
    new = doc.read_text()
    assert "| stale |" not in new and new.endswith("<!-- end table -->\n\nafter\n")
    rows = json.loads(src.read_text())["rows"]
    assert new.count("| mjx-humanoid |") == sum(r["model"] == "mjx-humanoid" for r in rows)
    assert "1 re-rendered" in capsys.readouterr().out
    assert main(["bench", "--report", "doc.md"]) == 0  # now current: nothing changes
    assert doc.read_text() == new and "0 re-rendered" in capsys.readouterr().out

    doc.write_text("<!-- table: standing r/missing.json -->\n<!-- end table -->\n")
    assert main(["bench", "--report", "doc.md"]) == 2
    assert "missing.json" in capsys.readouterr().err
    assert main(["bench", "--report", "absent.md"]) == 2
    with pytest.raises(InputError, match="unknown table renderer"):
        markdown.render("no-such", [])


def test_tuned_gains_variants_has_one_row_per_json_with_its_figures():
    paths = ["experiments/results/cpu/tuned-gains-seeds.json",
             "experiments/results/cpu/tuned-gains-seeds-minibatch8-lr0.05.json"]
    rows = markdown.render("tuned-gains-variants", paths, ROOT).splitlines()[2:]
    assert len(rows) == len(paths)
    for p, row in zip(paths, rows):
        t = json.loads((ROOT / p).read_text())["tuning"]
        assert f"**{100 * t['heldout_change']['mean']:+.1f} %" in row
        assert all(f"{100 * c:+.1f} %" in row for c in t["heldout_changes"])
        assert "--out" not in row and "--quiet" not in row and "--seeds 3" in row


def test_heldout_loss_reachable_rows_are_the_json_figures():
    paths = ["experiments/results/cpu/heldout-loss-reachable-adam.json",
             "experiments/results/cpu/heldout-loss-reachable-lbfgs.json",
             "experiments/results/gpu-h100/heldout-loss-reachable-adam.json"]
    rows = markdown.render("heldout-loss-reachable", paths, ROOT).splitlines()[2:]
    assert len(rows) == len(paths)
    for p, row in zip(paths, rows):
        d = json.loads((ROOT / p).read_text())
        a, b = d["heldout_initial"]["loss"], d["heldout_best"]["loss"]
        assert f"{a:.3f} → {b:.3f}" in row
        assert f"**{100 * (b / a - 1):+.1f} %**" in row
        assert d["losses"][d["best_iteration"]] == min(d["losses"])
        assert f"| {d['best_iteration']} / {d['iterations']} |" in row
