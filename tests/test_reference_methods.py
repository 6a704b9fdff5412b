"""Every method (and HaSD with its optional reward and SAC settings) trains to its committed reference
metrics bit for bit at a tiny size (tests/reference/make_reference.py, METHOD_CASES)."""
import pytest

from test_reference_metrics import check_case, load_reference_module

CASES = tuple(load_reference_module().METHOD_CASES)


@pytest.mark.parametrize("name", CASES)
def test_method_metrics_are_bit_identical(name, tmp_path):
    check_case(name, tmp_path)
