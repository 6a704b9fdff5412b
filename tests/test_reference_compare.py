"""The reference comparison itself, on hand-made records: exact on the reference's machine, first
chunks to a relative 1e-4 elsewhere (tests/reference/make_reference.py)."""
import copy

from test_reference_metrics import load_reference_module
from tests.reference import machine

REF = load_reference_module()
CASE = {"chunks": {"s0": [{"actor_loss": 0.0123456789, "coverage": 12, "lambda": 30.0},
                          {"actor_loss": 0.02, "coverage": 20, "lambda": 31.0}]},
        "eval": {"s0": {"coverage": 40, "hazard_rate": 0.05}}}


def _ref(machine_id):
    return {"lsd_tiny": {"config": {}, **copy.deepcopy(CASE)}, REF.MACHINE_KEY: {"id": machine_id}}


def test_machine_id_is_stable_and_names_jaxlib():
    a, b = machine(), machine()
    assert a == b and len(a["id"]) == 12 and a["jaxlib"]


def test_same_machine_compares_every_value_exactly():
    got = copy.deepcopy(CASE)
    got["eval"]["s0"]["hazard_rate"] = 0.05 + 2 ** -40  # far below any tolerance, still a difference
    bad, exact = REF.compare(_ref(machine()["id"]), "lsd_tiny", got)
    assert exact and bad == [f"lsd_tiny/eval/s0/hazard_rate: {got['eval']['s0']['hazard_rate']!r}, expected 0.05"]
    assert REF.compare(_ref(machine()["id"]), "lsd_tiny", copy.deepcopy(CASE)) == ([], True)


def test_other_machine_compares_first_chunks_loosely():
    got = copy.deepcopy(CASE)
    got["chunks"]["s0"][0]["actor_loss"] *= 1 + 1e-6     # within 1e-4: passes
    got["chunks"]["s0"][1]["actor_loss"] = 5.0           # later chunks and evaluations are not compared
    got["eval"]["s0"]["coverage"] = 3
    assert REF.compare(_ref("another"), "lsd_tiny", got) == ([], False)
    got["chunks"]["s0"][0]["lambda"] = 30.01             # 3e-4 off: a changed update rule
    got["chunks"]["s0"][0]["coverage"] = 13              # integers stay exact
    bad, exact = REF.compare(_ref("another"), "lsd_tiny", got)
    assert not exact and sorted(b.split(":")[0] for b in bad) == ["lsd_tiny/chunks/s0[0]/coverage",
                                                                 "lsd_tiny/chunks/s0[0]/lambda"]
    del got["chunks"]["s0"][1]
    assert REF.compare(_ref("another"), "lsd_tiny", got)[0] == ["lsd_tiny/chunks/s0: 1 entries, expected 2"]


def test_every_tiny_case_is_loosely_comparable_and_quick_is_not():
    assert set(REF.LOOSE_CASES) == set(REF.CASES) - {"hasd_quick"}
