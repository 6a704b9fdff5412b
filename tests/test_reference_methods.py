"""Every method (and HaSD with its optional reward and SAC settings, under every reward scale and with
per-run variants) trains to its committed reference metrics bit for bit at a tiny size
(tests/reference/make_reference.py, METHOD_CASES and SCALE_CASES)."""
import pytest

from test_reference_metrics import check_case, load_reference_module

_REF = load_reference_module()
CASES = tuple(_REF.METHOD_CASES) + tuple(_REF.SCALE_CASES)


@pytest.mark.parametrize("name", CASES)
def test_method_metrics_are_bit_identical(name, tmp_path):
    check_case(name, tmp_path)
