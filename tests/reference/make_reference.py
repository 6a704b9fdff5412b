"""Reference metrics of short training runs on CPU, for the bit-identity test (tests/test_reference_metrics.py).

    python -m tests.reference.make_reference            # rewrite tests/reference/metrics.json
    python -m tests.reference.make_reference --check    # rerun and compare, as the test does
    python -m tests.reference.make_reference --rebase   # rerun the stored configs on this machine, rewrite

Each case is one group trained and evaluated through the run-directory API on CPU; what is kept is
every chunk's metrics.jsonl line without the wall-clock fields, and every run's eval/metrics.json.
The resolved config of each case is stored beside its metrics and the test rebuilds the config from
it (through the run-directory config reader), so later changes to the presets do not change the
reference. Regenerate it (and say why in the commit) when a change is meant to alter training.

The file also records the machine it was made on (tests/reference `machine()`). On that kind of
machine the test compares every value exactly; on another (a different CPU generation or jaxlib)
the bits differ from the first update on, so it compares only each run's first chunk of the tiny
cases (LOOSE_CASES), to a relative 1e-4, which still catches a change to the update rules.
`--rebase` moves the reference to this machine without touching its configs: the way to follow CI
onto new hardware.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
REFERENCE = os.path.join(HERE, "metrics.json")
MACHINE_KEY = "machine"  # the top-level entry that is not a case
LOOSE_RTOL = 1e-4
# Metric keys renamed since the reference was written: compared under their names today.
RENAMED_METRICS = {"alpha_ent": "temperature"}

# The HaSD quick preset, 20K env steps, alpha 0 (LSD's reward) and 0.2, two feedback sessions.
HASD_QUICK = dict(env="nav2d", method="hasd", preset="quick", steps=20_000, alphas=(0.0, 0.2), seeds=1,
                  chunk=5_000, eval_skills=64, curve_skills=16, buffer_size=40_000,
                  overrides={"feedback.start": 8_000, "feedback.frequency": 4_000, "feedback.sessions": 2,
                             "feedback.queries": 32, "feedback.max_epochs": 20, "scale.mode": "raw",
                             "scale.threshold": 0.7})
# Every other method (and HaSD with the optional reward and SAC settings) at a tiny size: 2400 env
# steps of 4 envs, updates from 600, feedback sessions at 1200 and 1800 (CDP: its own schedule).
TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 600, "feedback.sessions": 2, "feedback.queries": 8, "feedback.max_epochs": 3,
        "feedback.segment": 10}
TINY_SCHEDULE = {"feedback.start": 1200, "feedback.frequency": 600}
# the HaSD cases outside SCALE_CASES read the paper's equation literally; every case keeps CDP's tau, 0.7
RAW = {"scale.mode": "raw", "scale.threshold": 0.7}


def _tiny(method: str, **overrides) -> dict:
    schedule = {} if method == "cdp" else TINY_SCHEDULE
    return dict(env="nav2d", method=method, preset="quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000,
                eval_skills=16, overrides={**TINY, **schedule, **overrides})


CASES = {"hasd_quick": HASD_QUICK}
METHOD_CASES = {
    "ahasd_tiny": _tiny("ahasd", **RAW),
    "lsd_tiny": _tiny("lsd"),
    "diayn_tiny": _tiny("diayn"),
    "smerl_tiny": _tiny("smerl"),
    "smerl_diayn_tiny": _tiny("smerl", **{"smerl.bonus": "diayn"}),
    "smerl_pbrl_tiny": _tiny("smerl_pbrl"),
    "cdp_tiny": _tiny("cdp", **{"cdp.fit_samples": 2000, "cdp.fit_steps": 50}),
    "hasd_options_tiny": _tiny("hasd", alphas=(0.5,), **{
        "feedback.selection": "disagreement", "feedback.reward_input": "next_state", "feedback.pessimism": 0.5,
        "feedback.teacher_beta": 1.0, "feedback.query_window": 600, "skill.dsd_scale": 2.0,
        "sac.compensate_delay": True, "sac.alpha_lr": 1e-3, **RAW}),
}
# HaSD under each reward scale but raw (hasd_jax/reward_scale.py), and a group of per-run variants
SCALE_CASES = {f"hasd_{mode}_tiny": _tiny("hasd", alphas=(0.0, 0.5), **{"scale.mode": mode, "scale.threshold": 0.7})
               for mode in ("metra", "normalised", "threshold", "gate")}
SCALE_CASES["hasd_variants_tiny"] = _tiny("hasd", variants=(
    (("sac.critic_lr", 1e-3), ("skill.dsd_scale", 1.0), ("feedback.query_window", 0)),
    (("sac.critic_lr", 3e-4), ("skill.dsd_scale", 3.0), ("feedback.query_window", 600))), **RAW)
CASES.update(METHOD_CASES)
CASES.update(SCALE_CASES)
# the cases whose first chunk (1200 env steps, 600 updates) is short enough to compare on another machine;
# hasd_quick's first chunk (5000 steps) already differs by percents there
LOOSE_CASES = tuple(METHOD_CASES) + tuple(SCALE_CASES)


def case_config(case: dict):
    """The case's config resolved from today's presets (used only to write a new reference)."""
    from hasd_jax.config import make_config

    kw = {k: v for k, v in case.items() if k not in ("env", "method", "preset", "overrides")}
    return make_config(case["env"], case["method"], case["preset"], **kw, **case["overrides"])


def run_case(cfg_dict: dict, root: str) -> dict:
    """Train and evaluate one group from its stored config dict; its chunk lines and evaluations."""
    from hasd_jax import evaluate, runner
    from hasd_jax.config import config_from_dict
    from hasd_jax.loop import WALL_CLOCK_KEYS

    cfg = config_from_dict(cfg_dict)
    rd = runner.create_group(cfg, root, "reference")
    trainer, states = runner.train_group(rd, cfg, progress=False)
    evaluate.evaluate_group(rd, trainer, states)
    out = {"chunks": {}, "eval": {}}
    for r in rd.load()[1]:
        run = rd.run(r["name"])
        out["chunks"][r["name"]] = [{k: v for k, v in rec.items() if k not in WALL_CLOCK_KEYS}
                                    for rec in run.read_metrics()]
        out["eval"][r["name"]] = run.read_eval()
    return out


def renamed(ref: dict) -> dict:
    """A stored case's chunks and evaluations with metric keys under their names today."""
    chunks = {run: [{RENAMED_METRICS.get(k, k): v for k, v in rec.items()} for rec in lines]
              for run, lines in ref["chunks"].items()}
    return {"chunks": chunks, "eval": ref["eval"]}


def differences(want, got, path: str = "", rtol: float = 0.0) -> list[str]:
    """Every place where `got` differs from `want`: floats exactly (NaN equals NaN), or to a relative
    `rtol` when it is given."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{path}/{k}: missing" for k in want if k not in got]
        out += [f"{path}/{k}: unexpected" for k in got if k not in want]
        for k in want:
            if k in got:
                out += differences(want[k], got[k], f"{path}/{k}", rtol)
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{path}: {len(got)} entries, expected {len(want)}"]
        return [d for i, (a, b) in enumerate(zip(want, got)) for d in differences(a, b, f"{path}[{i}]", rtol)]
    if isinstance(want, float) and isinstance(got, float):
        if math.isnan(want) and math.isnan(got):
            return []
        if rtol and math.isclose(want, got, rel_tol=rtol, abs_tol=1e-12):
            return []
    if type(want) is not type(got) or want != got:
        return [f"{path}: {got!r}, expected {want!r}" + (f" (rtol {rtol})" if rtol else "")]
    return []


def first_chunk_differences(want: dict, got: dict, name: str, rtol: float = LOOSE_RTOL) -> list[str]:
    """`differences` of each run's first chunk to a relative `rtol`, and of the runs and their chunk
    counts: the check on a machine other than the reference's, where only the first chunk is close
    enough to compare."""
    counts = [f"{name}/chunks/{run}: {len(got['chunks'][run])} entries, expected {len(lines)}"
              for run, lines in want["chunks"].items()
              if run in got["chunks"] and len(got["chunks"][run]) != len(lines)]
    if counts:
        return counts
    first = lambda case: {f"{run}[0]": lines[0] for run, lines in case["chunks"].items() if lines}  # noqa: E731
    return differences(first(want), first(got), f"{name}/chunks", rtol)


def made_here(ref: dict) -> bool:
    """Whether the reference file `ref` was made on this kind of machine (tests/reference `machine()`)."""
    from tests.reference import machine

    return ref.get(MACHINE_KEY, {}).get("id") == machine()["id"]


def compare(ref: dict, name: str, got: dict) -> tuple[list[str], bool]:
    """(differences, exact): every value exactly on the reference's machine, else the first chunks."""
    exact = made_here(ref)
    want = renamed(ref[name])
    return (differences(want, got, name) if exact else first_chunk_differences(want, got, name)), exact


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="rerun the stored configs and compare with the reference")
    mode.add_argument("--rebase", action="store_true",
                      help="rerun the stored configs on this machine and rewrite their metrics (each config written back as read)")
    p.add_argument("--out", default=REFERENCE)
    p.add_argument("--cases", default=",".join(CASES), help="comma-separated, default: all")
    a = p.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from tests.reference import PORTABLE_XLA_FLAGS, machine

    os.environ["XLA_FLAGS"] = f"{PORTABLE_XLA_FLAGS} {os.environ.get('XLA_FLAGS', '')}"
    names = [c for c in a.cases.split(",") if c]
    unknown = [c for c in names if c not in CASES]
    if unknown:
        print(f"error: unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}", file=sys.stderr)
        return 2
    from hasd_jax.config import config_from_dict
    if a.check:
        with open(a.out) as f:
            ref = json.load(f)
        bad = []
        exact = made_here(ref)
        for name in names if exact else [n for n in names if n in LOOSE_CASES]:
            with tempfile.TemporaryDirectory() as tmp:
                got = run_case(ref[name]["config"], tmp)
            bad += compare(ref, name, got)[0]
        how = "bit for bit" if exact else f"first chunks to rtol {LOOSE_RTOL} (another machine than the reference's)"
        print("\n".join(bad) if bad else f"identical, {how}")
        return 1 if bad else 0
    ref = {}
    if os.path.isfile(a.out):
        with open(a.out) as f:
            ref = json.load(f)
    left = sorted(set(CASES) - set(names))
    if ref and not made_here(ref) and left:
        print(f"error: the reference was made on another machine; rewrite every case (left out: {', '.join(left)})",
              file=sys.stderr)
        return 2
    if a.rebase and any(name not in ref for name in names):
        print(f"error: --rebase reruns stored cases; not stored: {', '.join(n for n in names if n not in ref)}",
              file=sys.stderr)
        return 2
    for name in names:
        cfg = config_from_dict(ref[name]["config"]) if a.rebase else case_config(CASES[name])
        with tempfile.TemporaryDirectory() as tmp:
            ref[name] = {"config": cfg.to_dict(), **run_case(cfg.to_dict(), tmp)}
    ref[MACHINE_KEY] = machine()
    with open(a.out, "w") as f:
        json.dump(ref, f, indent=1, sort_keys=True)
        f.write("\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
