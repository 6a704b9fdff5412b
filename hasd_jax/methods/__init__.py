"""The methods, one plug-in each (`hasd_jax.methods.base.Method`), in one explicit registry.

`METHODS` maps a name to its plug-in; `hasd_jax.config` reads a method's flags, options, preset tweaks
and checks through it, and the trainer its flags and hooks, never its name. A new method is one module
and one `register` call (a test can register one of its own).
"""
from __future__ import annotations

from hasd_jax.methods import cdp, diayn, hasd, lsd, smerl
from hasd_jax.methods.base import Context, Method, Parts

METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add `method` under its name (a name taken by another plug-in is a ValueError)."""
    if method.name in METHODS and METHODS[method.name] is not method:
        raise ValueError(f"a method named {method.name!r} is already registered")
    METHODS[method.name] = method
    return method


for _m in (lsd.METHOD, hasd.HASD, hasd.AHASD, diayn.METHOD, smerl.SMERL_GT, smerl.SMERL_PBRL, cdp.METHOD):
    register(_m)


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return METHODS[name]


__all__ = ["METHODS", "Context", "Method", "Parts", "get_method", "register"]
