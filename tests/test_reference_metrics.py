"""A short HaSD quick-preset group trains and evaluates to the committed reference metrics bit for bit.

The reference (tests/reference/metrics.json, written by `python -m tests.reference.make_reference`) holds
the group's resolved config, every chunk's metrics.jsonl line (without wall-clock fields) and every
run's eval/metrics.json. The group is rebuilt from the stored config, so preset changes do not move it;
a change meant to alter training regenerates the reference.
"""
import importlib.util
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))


def load_reference_module():
    spec = importlib.util.spec_from_file_location("make_reference", os.path.join(HERE, "reference", "make_reference.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def check_case(name: str, tmp_path) -> None:
    ref_mod = load_reference_module()
    with open(ref_mod.REFERENCE) as f:
        ref = json.load(f)[name]
    got = ref_mod.run_case(ref["config"], str(tmp_path))
    bad = ref_mod.differences(ref_mod.renamed(ref), got, name)
    assert not bad, "\n".join(bad[:40])


def test_hasd_quick_metrics_are_bit_identical(tmp_path):
    check_case("hasd_quick", tmp_path)
