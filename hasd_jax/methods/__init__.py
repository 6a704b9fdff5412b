"""The methods, one plug-in each (`hasd_jax.methods.base.Method`), in one explicit registry.

`METHODS` maps a name to its plug-in; `hasd_jax.config` derives its method lists from it, and the
trainer reads only a method's flags and hooks, never its name.
"""
from __future__ import annotations

from hasd_jax.methods import cdp, diayn, hasd, lsd, smerl
from hasd_jax.methods.base import Method, Parts

METHODS: dict[str, Method] = {
    "lsd": lsd.METHOD,
    "hasd": hasd.HASD,
    "ahasd": hasd.AHASD,
    "diayn": diayn.METHOD,
    "smerl": smerl.SMERL_GT,
    "smerl_pbrl": smerl.SMERL_PBRL,
    "cdp": cdp.METHOD,
}


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return METHODS[name]


__all__ = ["METHODS", "Method", "Parts", "get_method"]
