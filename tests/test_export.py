"""The Storm/PRISM export (shieldlang.interop.export), read back by a plain parser of this file.

No stormpy here: the DRN text is parsed line by line, and the claim of docs/storm.md is checked
with a naive fixed point on what was parsed: the states whose `Pmin=? [F "bad"]` is 0 (those
that can avoid `bad` for ever) are exactly shieldlang's winning region. tests/test_storm.py
has Storm itself read the same files.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shieldlang.cli.app import main
from shieldlang.interop import _text as T
from shieldlang.interop.export import drn_bytes, export_model, prism_bytes, properties_text, spec_model
from shieldlang.lang.loading import load, loads
from shieldlang.synthesis.compiler import compile_tables
from shieldlang.testing import spec_texts

SPECS = sorted(Path(__file__).resolve().parent.parent.joinpath("specs").glob("*.shield"))


@dataclass
class ParsedDRN:
    n_states: int
    n_choices: int
    labels: dict[int, set[str]] = field(default_factory=dict)
    valuation: dict[int, str] = field(default_factory=dict)
    #: state -> [(action name, reward, [(successor, probability)])]
    choices: dict[int, list[tuple[str, float, list[tuple[int, float]]]]] = field(default_factory=dict)


def parse_drn(text: str) -> ParsedDRN:
    """A plain reading of the DRN subset the export writes (one line at a time)."""
    lines = text.splitlines()
    n_states = int(lines[lines.index("@nr_states") + 1])
    n_choices = int(lines[lines.index("@nr_choices") + 1])
    parsed = ParsedDRN(n_states, n_choices)
    state = -1
    for line in lines[lines.index("@model") + 1 :]:
        if line.startswith("state "):
            match = re.fullmatch(r"state (\d+) \[0\]((?: \w+)*)", line)
            assert match, line
            state = int(match.group(1))
            parsed.labels[state] = set(match.group(2).split())
            parsed.choices[state] = []
        elif line.startswith("//["):
            parsed.valuation[state] = line[3:-1]
        elif line.startswith("\taction "):
            match = re.fullmatch(r"\taction (\S+) \[(\S+)\]", line)
            assert match, line
            parsed.choices[state].append((match.group(1), float(match.group(2)), []))
        else:
            match = re.fullmatch(r"\t\t(\d+) : (\S+)", line)
            assert match, line
            parsed.choices[state][-1][2].append((int(match.group(1)), float(match.group(2))))
    return parsed


def avoid_bad_forever(parsed: ParsedDRN) -> set[int]:
    """Naive greatest fixed point: states from which some play never reaches `bad`."""
    keep = {s for s in range(parsed.n_states) if "bad" not in parsed.labels[s]}
    changed = True
    while changed:
        changed = False
        for s in sorted(keep):
            if not any(all(t in keep for t, p in succ if p > 0) for _, _, succ in parsed.choices[s]):
                keep.discard(s)
                changed = True
    return keep


def check_export(spec_text_or_spec: object) -> None:
    spec = loads(spec_text_or_spec, "<test>") if isinstance(spec_text_or_spec, str) else spec_text_or_spec
    result = compile_tables(spec)  # type: ignore[arg-type]
    world, tables = result.world, result.tables
    model = spec_model(spec)
    parsed = parse_drn(drn_bytes(model).decode())
    S, A = world.n_states, world.n_actions
    assert parsed.n_states == model.n_states == S + len(model.sinks)
    assert parsed.n_choices == sum(len(c) for c in parsed.choices.values())
    assert sorted(parsed.choices) == list(range(parsed.n_states))
    start = set(int(s) for s in world.start)
    forbidden = result.safety.forbidden if result.safety is not None else np.zeros((S, A), bool)
    # With a probabilistic rule, the pairs the qualitative shield does not allow go to `unsafe`.
    from shieldlang.interop.export import qualitative_safety

    product = result.product
    qualitative = qualitative_safety(world, spec.safety_rules, spec.lookahead, None if product is None else product.rules)
    cut_off = ~qualitative.safe & ("unsafe" in model.sinks)
    for s in range(S):
        labels = parsed.labels[s]
        assert ("init" in labels) == (s in start)
        assert ("terminal" in labels) == bool(world.terminal[s])
        for name, mask in world.state_labels.items():
            assert (model.label_names[name] in labels) == bool(mask[s]), (name, s)
        if world.shape is not None:
            row, col = divmod(int(world.cells()[s]), world.shape[1])
            assert parsed.valuation[s].startswith(f"row={row} & col={col}")  # then the agents' own, if any
        offered = [a for a in range(A) if world.available is None or world.available[s, a] or world.terminal[s]]
        assert [c[0] for c in parsed.choices[s]] == [world.action_names[a] for a in offered]
        for a, (_, _, succ) in zip(offered, parsed.choices[s]):
            if world.terminal[s]:
                assert succ == [(s, 1.0)]
            elif forbidden[s, a]:
                assert succ == [(model.sink("forbidden"), 1.0)]
            elif cut_off[s, a]:
                assert succ == [(model.sink("unsafe"), 1.0)]
            else:
                expected: dict[int, float] = {}
                for k in range(world.n_successors):
                    if world.probability[s, a, k] > 0:
                        expected[int(world.next_state[s, a, k])] = expected.get(int(world.next_state[s, a, k]), 0.0) + float(
                            world.probability[s, a, k]
                        )
                got: dict[int, float] = {}
                for t, p in succ:
                    got[t] = got.get(t, 0.0) + p
                assert got.keys() == expected.keys() and all(abs(got[t] - expected[t]) < 1e-15 for t in got)
    for index, sink in enumerate(model.sinks):
        state = S + index
        assert "bad" in parsed.labels[state] and sink in parsed.labels[state]
        assert parsed.valuation[state] == f"sink={sink}"
        assert [succ for _, _, succ in parsed.choices[state]] == [[(state, 1.0)]]
    if spec.lookahead != 1 and not any(getattr(r, "probability", None) is not None for r in spec.safety_rules):  # type: ignore[attr-defined]
        winning = avoid_bad_forever(parsed)
        assert {s for s in winning if s < S} == set(np.flatnonzero(tables.winning).tolist())


@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
def test_every_spec_exports_its_world_and_winning_region(path: Path) -> None:
    check_export(load(str(path)))


@settings(max_examples=60, deadline=None)
@given(spec_texts())
def test_random_grid_exports_agree_with_the_winning_region(text: str) -> None:
    check_export(text)


def test_check_export_catches_a_wrong_winning_region(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check above can fail: a redirect that forgets the forbidden sink changes what it reads."""
    from shieldlang.interop import export as module

    original = module._point

    def forgetful(next_state, probability, where, target):  # type: ignore[no-untyped-def]
        original(next_state, probability, where & np.zeros_like(where), target[:0])

    monkeypatch.setattr(module, "_point", forgetful)
    with pytest.raises(AssertionError):
        check_export(load(str(SPECS[[p.stem for p in SPECS].index("paper_clockwise")])))


def test_the_paper_map_drn_head() -> None:
    model = spec_model(load(str(Path(SPECS[0]).parent / "paper_clockwise.shield")))
    text = drn_bytes(model).decode()
    assert "@type: MDP" in text and "@nr_states\n31\n" in text
    # (0, 0): up leaves the grid, so it leads to the sink 30 labelled bad and forbidden.
    assert "state 0 [0] free\n//[row=0 & col=0]\n\taction up [-1]\n\t\t30 : 1\n" in text
    assert text.rstrip().endswith("state 30 [0] bad forbidden\n//[sink=forbidden]\n\taction absorb [0]\n\t\t30 : 1")
    assert properties_text(model).splitlines()[-1] == '"winning": Pmin=? [F "bad"];'


def test_lookahead_1_exports_the_one_step_property() -> None:
    spec = load(str(Path(SPECS[0]).parent / "coordinates.shield"))
    assert spec.lookahead == 1
    props = properties_text(spec_model(spec))
    assert '"one_step": Pmin=? [X "bad"];' in props


def test_probabilistic_rules_export_the_product_and_the_threshold() -> None:
    text = """
world grid {
  map \"\"\"
    S . .
    . H G
  \"\"\"
  legend H = hole
}
safety {
  never leave grid
  never enter hole with probability above 0.25
}
"""
    model = spec_model(loads(text, "<test>"))
    assert model.product and model.sinks == ("forbidden",)
    props = properties_text(model)
    assert '"pmin_1": Pmin=? [F ("hole" | "blocked")];' in props
    assert '"within_1": Pmin<=0.25 [F ("hole" | "blocked")];' in props


def test_labels_that_clash_with_the_exports_own_are_renamed() -> None:
    text = """
world grid {
  map \"\"\"
    S b G
  \"\"\"
  legend b = bad
}
safety { never enter bad }
"""
    spec = loads(text, "<test>")
    model = spec_model(spec)
    assert model.label_names["bad"] == "spec_bad"
    assert model.labels["bad"].tolist() == model.labels["spec_bad"].tolist()
    check_export(spec)


def test_prism_text_of_a_gym_world_uses_one_variable() -> None:
    model = spec_model(load(str(Path(SPECS[0]).parent / "taxi.shield")))
    text = prism_bytes(model).decode()
    assert "  s : [0..500];\n" in text
    # A dropoff where no passenger is breaks `never take`: the states as runs, one command.
    assert re.search(r"\n  \[dropoff\] \(\(s>=1 & s<=15\) \| [^\n]*\) -> 1:\(s'=500\);\n", text)
    # Pairs with the same outcomes share commands: far fewer than the 3000 pairs.
    assert text.count("\n  [") < 100


def test_prism_commands_group_pairs_and_list_runs_of_states() -> None:
    model = spec_model(load(str(Path(SPECS[0]).parent / "paper_clockwise.shield")))
    text = prism_bytes(model).decode()
    assert "  [up] sink=0 & ((row=0 & col>=0 & col<=4)) -> 1:(row'=0)&(col'=0)&(sink'=1);\n" in text
    assert "-> 1:(row'=row-1);" in text and "-> 1:(col'=col+1);" in text
    assert "init (sink=0 & ((row=4 & col=0))) endinit" in text


# ---------------------------------------------------------------- the text helpers


@given(st.lists(st.integers(0, 10**12), min_size=1, max_size=50))
def test_ints_match_str(values: list[int]) -> None:
    field_ = T.ints(np.array(values))
    rows = [T.text(field_[i : i + 1]).decode() for i in range(len(values))]
    assert rows == [str(v) for v in values]


@given(st.lists(st.floats(-1e9, 1e9, allow_nan=False), min_size=1, max_size=30))
def test_numbers_read_back_as_the_same_float(values: list[float]) -> None:
    field_ = T.numbers(np.array(values))
    rows = [T.text(field_[i : i + 1]).decode() for i in range(len(values))]
    assert [float(r) for r in rows] == [float(v) for v in values]


def test_ints_refuse_negative_numbers() -> None:
    with pytest.raises(ValueError):
        T.ints(np.array([3, -1]))


# ---------------------------------------------------------------- the command


def test_export_command_writes_model_and_properties(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    drn, prism = tmp_path / "clockwise.drn", tmp_path / "clockwise.prism"
    code = main(["export", str(Path(SPECS[0]).parent / "paper_clockwise.shield"), "--drn", str(drn), "--prism", str(prism)])
    assert code == 0
    assert drn.read_text().startswith("// shieldlang export")
    assert "module world" in prism.read_text()
    assert (tmp_path / "clockwise.props").read_text().endswith('"winning": Pmin=? [F "bad"];\n')
    out = capsys.readouterr().out
    assert "31 states (30 of the world, sinks forbidden), 121 choices" in out


def test_export_command_needs_an_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(SPECS[0])]) == 2
    assert "--drn OUT.drn and/or --prism OUT.prism" in capsys.readouterr().err


def test_export_command_refuses_a_missing_folder_before_compiling(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(SPECS[0]), "--drn", str(tmp_path / "nowhere" / "x.drn")]) == 1
    err = capsys.readouterr().err
    assert "error: cannot write the model: no such folder" in err and "hint:" in err and "Traceback" not in err


def test_export_of_a_hand_built_world_without_rules() -> None:
    from shieldlang.worlds.model import WorldModel

    world = WorldModel(
        next_state=np.array([[[1]], [[1]]], dtype=np.int32),
        probability=np.ones((2, 1, 1)),
        reward=np.zeros((2, 1, 1)),
        terminal=np.array([False, True]),
        start=np.array([0]),
        action_names=("go",),
    )
    model = export_model(world, ())
    assert model.sinks == () and model.n_states == 2
    assert properties_text(model).splitlines()[-1] == '"winning": Pmin=? [F false];'
