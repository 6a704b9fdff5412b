"""A short HaSD quick-preset group trains and evaluates to the committed reference metrics bit for bit
(on the reference's machine; tests/reference/make_reference.py).

The reference (tests/reference/metrics.json, written by `python -m tests.reference.make_reference`) holds
the group's resolved config, every chunk's metrics.jsonl line (without wall-clock fields) and every
run's eval/metrics.json. The group is rebuilt from the stored config, so preset changes do not move it;
a change meant to alter training regenerates the reference.
"""
import importlib.util
import json
import os
import warnings

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))


def load_reference_module():
    spec = importlib.util.spec_from_file_location("make_reference", os.path.join(HERE, "reference", "make_reference.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def check_case(name: str, tmp_path) -> None:
    """Bit for bit on the machine the reference was made on; elsewhere each run's first chunk to 1e-4
    (make_reference's docstring says why), with a warning that says so."""
    ref_mod = load_reference_module()
    with open(ref_mod.REFERENCE) as f:
        ref = json.load(f)
    made_on = ref.get(ref_mod.MACHINE_KEY, {})
    if not ref_mod.made_here(ref) and name not in ref_mod.LOOSE_CASES:
        pytest.skip(f"{name}: not the reference's machine ({made_on}) and its first chunk is too long to compare "
                    "here; the tiny cases check the same step (make_reference --rebase makes it exact here)")
    got = ref_mod.run_case(ref[name]["config"], str(tmp_path))
    bad, exact = ref_mod.compare(ref, name, got)
    if not exact:
        warnings.warn(f"{name}: not the reference's machine ({made_on}), first chunks "
                      f"compared to rtol {ref_mod.LOOSE_RTOL}; `python -m tests.reference.make_reference --rebase` "
                      "on this machine makes the test exact here", stacklevel=2)
    assert not bad, "\n".join(bad[:40])


def test_hasd_quick_metrics_are_bit_identical(tmp_path):
    check_case("hasd_quick", tmp_path)
