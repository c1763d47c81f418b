"""`shieldlang analyze`: the statistics against independent references (scipy's own Wilcoxon,
alpha from the covariance matrix), the shipped synthetic data set end to end, and bad input."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from shieldlang.errors import DataError
from shieldlang.studio.analysis import (
    TRANSPARENCY,
    analyze,
    cronbach_alpha,
    load_responses,
    stars,
    wilcoxon_signed_rank,
)
from shieldlang.studio.store import Store
from shieldlang.studio.study import load_study
from tests.conftest import ROOT, assert_no_traceback, run_shieldlang

ratings = st.lists(st.integers(1, 7), min_size=6, max_size=40)


@given(st.data())
def test_wilcoxon_matches_scipy(data: st.DataObject) -> None:
    first = data.draw(ratings)
    second = data.draw(st.lists(st.integers(1, 7), min_size=len(first), max_size=len(first)))
    n, w_plus, w_minus, z, p = wilcoxon_signed_rank(first, second)
    differences = np.array(second) - np.array(first)
    assert n == int(np.count_nonzero(differences))
    if n == 0:
        assert (z, p) == (0.0, 1.0)
        return
    assert w_plus + w_minus == pytest.approx(n * (n + 1) / 2)
    reference = stats.wilcoxon(second, first, zero_method="wilcox", correction=False, method="approx")
    assert p == pytest.approx(reference.pvalue, rel=1e-9, abs=1e-12)
    assert z <= 0 and abs(z) == pytest.approx(abs(reference.zstatistic), rel=1e-9, abs=1e-12)


def test_wilcoxon_by_hand() -> None:
    # Differences 1, 2, -3, 4, 5 (one zero dropped): W- = 3, W+ = 12; z = (3 - 7.5) / sqrt(13.75).
    n, w_plus, w_minus, z, p = wilcoxon_signed_rank([1, 1, 4, 1, 1, 2], [2, 3, 1, 5, 6, 2])
    assert (n, w_plus, w_minus) == (5, 12.0, 3.0)
    assert z == pytest.approx((3 - 7.5) / math.sqrt(13.75))
    assert p == pytest.approx(2 * stats.norm.cdf(z))


def _alpha_from_covariance(matrix: np.ndarray) -> float:
    covariance = np.cov(matrix, rowvar=False)
    k = matrix.shape[1]
    return float(k / (k - 1) * (1 - np.trace(covariance) / covariance.sum()))


@settings(max_examples=40)
@given(st.integers(2, 6).flatmap(lambda k: st.lists(st.lists(st.integers(1, 7), min_size=k, max_size=k), min_size=3, max_size=30)))
def test_alpha_matches_the_covariance_formula(rows: list[list[int]]) -> None:
    matrix = np.array(rows, dtype=float)
    if matrix.sum(axis=1).var() == 0:
        assert math.isnan(cronbach_alpha(matrix))
        return
    assert cronbach_alpha(matrix) == pytest.approx(_alpha_from_covariance(matrix))


def test_alpha_of_identical_items_is_one_and_of_one_item_undefined() -> None:
    column = np.array([[1], [3], [4], [6]], dtype=float)
    assert cronbach_alpha(np.hstack([column, column, column])) == pytest.approx(1.0)
    assert math.isnan(cronbach_alpha(column))


def test_stars_are_the_papers() -> None:
    assert [stars(p) for p in (0.2, 0.05, 0.049, 0.0011, 0.001, 0.0001)] == ["", "", "*", "*", "**", "**"]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("synthetic") / "study.csv"
    env = {"PYTHONPATH": str(ROOT), "PATH": str(Path(sys.executable).parent)}
    subprocess.run([sys.executable, str(ROOT / "examples" / "synthetic_study.py"), str(path)], check=True, env=env, capture_output=True)
    return path


def test_the_synthetic_data_set_reproduces_the_papers_shape(synthetic: Path) -> None:
    result = analyze(load_responses(synthetic), drop=["uncanny", "weird"])
    assert len(result.participants) == 26
    assert result.conditions == ["L1", "L2", "L3", "L4"]
    means = {c: result.descriptives[TRANSPARENCY][c].mean for c in result.conditions}
    assert max(means, key=means.__getitem__) == "L3"
    assert result.test(TRANSPARENCY, "L3", "L4").p < 0.001
    # T is the weighted sum of each participant's L, P and E.
    for participant in result.participants[:5]:
        expected = sum(
            w * result.scores[f]["L2"][participant] for f, w in (("Legibility", 0.385), ("Predictability", 0.352), ("Expectability", 0.299))
        )
        assert result.scores[TRANSPARENCY]["L2"][participant] == pytest.approx(expected)
    disturbance = next(r for r in result.reliability if r.factor == "Disturbance")
    assert disturbance.kept == ["scary", "creepy"]
    assert all(disturbance.alpha_all[c] < 0.6 < disturbance.alpha_kept[c] for c in result.conditions)
    sociability = next(r for r in result.reliability if r.factor == "Sociability")
    assert all(a > 0.7 for a in sociability.alpha_all.values())


def test_the_command_on_the_synthetic_data(synthetic: Path, tmp_path: Path) -> None:
    result = run_shieldlang(
        "analyze",
        str(synthetic),
        "--drop",
        "uncanny",
        "--drop",
        "weird",
        "--plot",
        str(tmp_path / "fig"),
        "--json",
        str(tmp_path / "out.json"),
        "--tests-csv",
        str(tmp_path / "t.csv"),
    )
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    assert "Wilcoxon signed-rank tests" in result.stdout and "Cronbach's alpha" in result.stdout
    assert "without uncanny, weird (scored so)" in result.stdout
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == [
        "hries.png",
        "safety-comfort-reliability.png",
        "transparency-factors.png",
        "transparency.png",
    ]
    assert all((tmp_path / "fig" / name).read_bytes()[:4] == b"\x89PNG" for name in ("hries.png", "transparency.png"))
    data = json.loads((tmp_path / "out.json").read_text())
    assert data["participants"] == 26 and len(data["wilcoxon"]) == 11 * 6
    with (tmp_path / "t.csv").open() as handle:
        assert len(list(csv.DictReader(handle))) == 11 * 6


def test_the_database_and_its_export_give_the_same_analysis(synthetic: Path, tmp_path: Path) -> None:
    study = load_study("paper")
    store = Store(tmp_path / "study.db", study.source)
    with synthetic.open() as handle:  # 8 of the participants: each answer is its own (synced) transaction
        rows = [r for r in csv.DictReader(handle) if int(r["participant"][1:]) <= 8]
    for code in dict.fromkeys(r["participant"] for r in rows):
        store.enroll(code, study.order)
    for r in rows:
        store.answer(r["participant"], r["questionnaire"], r["condition"] or None, r["item"], r["factor"], r["value"])
    (tmp_path / "export.csv").write_text(store.export_csv())
    from_db = analyze(load_responses(tmp_path / "study.db"))  # the study file's drop list
    from_csv = analyze(load_responses(tmp_path / "export.csv"), drop=["uncanny", "weird"])
    assert from_db.dropped == ("uncanny", "weird")
    assert len(from_db.participants) == 8 and from_db.factors[:4] == ["Legibility", "Predictability", "Expectability", TRANSPARENCY]
    for key in ("wilcoxon", "cronbach_alpha"):
        # Rows in a canonical order: within a factor, the two sources may list rows differently.
        a, b = (sorted(r.to_json()[key], key=lambda row: json.dumps(row, sort_keys=True)) for r in (from_db, from_csv))
        assert a == b


@pytest.mark.parametrize(
    "content, message",
    [
        ("participant,condition,item\nP1,L1,a\n", "the CSV has no column 'factor'"),
        ("participant,condition,factor,item,value\nP1,,age,age,30\n", "no answers given within a condition"),
        ("participant,condition,factor,item,value\nP1,L1,F,a,3\nP1,L1,F,a,4\n", "participant P1 answered a under L1 twice"),
        ("participant,condition,factor,item,value\nP1,L1,F,a,inf\n", "the value 'inf' is not a finite number"),
    ],
)
def test_bad_data_is_reported_not_raised(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(DataError) as caught:
        load_responses(path)
    assert message in caught.value.message
    result = run_shieldlang("analyze", str(path))
    assert_no_traceback(result)
    assert result.returncode == 1 and message in result.stderr


def test_missing_files_and_unknown_drops(tmp_path: Path, synthetic: Path) -> None:
    result = run_shieldlang("analyze", str(tmp_path / "none.db"))
    assert result.returncode == 1 and "no such file" in result.stderr
    result = run_shieldlang("analyze", str(synthetic), "--drop", "uncany")
    assert_no_traceback(result)
    assert result.returncode == 1 and "--drop names 'uncany'" in result.stderr and "did you mean `uncanny`?" in result.stderr
