"""The step profiler's reading of traces and HLO (benchmarks/profile_step.py)."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from benchmarks import profile_step as ps


def test_scope_of_takes_the_innermost_known_scope_through_transform_wrappers():
    assert ps.scope_of("jit(chunk)/while/body/vmap(feedback)/cond/branch_1_fun/dot_general") == "feedback"
    assert ps.scope_of("jit(chunk)/sample/x/transpose(jvp(critic_update))/Dense_0/dot_general") == "critic_update"
    assert ps.scope_of("jit(chunk)/while/body/add") == "other"
    assert ps.scope_of("") == "other"


def test_op_scopes_reads_instruction_names_and_their_name_stack():
    hlo = ('  %fusion.3 = f32[4]{0} fusion(%p), kind=kLoop, calls=%fc, metadata={op_name="jit(f)/act/tanh" '
           'stack_frame_id=2}\n  ROOT %copy.7 = u32[2]{0} copy(%g)\n'
           '  ROOT %dot.1 = f32[2]{0} dot(%a, %b), metadata={op_name="jit(f)/vmap(critic_update)/dot_general"}\n')
    assert ps.op_scopes(hlo) == {"fusion.3": "jit(f)/act/tanh", "dot.1": "jit(f)/vmap(critic_update)/dot_general"}


def test_op_scopes_gives_a_library_fusion_without_metadata_its_input_scope():
    """XLA CPU's dot fusions carry no metadata: they take their first operand's, through chains."""
    hlo = ('%fused_computation.9 (p: f32[4,4]) -> f32[4,4] {\n  ROOT %dot.2 = f32[4,4]{1,0} dot(%p, %p)\n}\n\n'
           'ENTRY %main (x: f32[4,4]) -> f32[4,4] {\n'
           '  %relu.1 = f32[4,4]{1,0} maximum(%x, %c), metadata={op_name="jit(f)/vmap(phi_update)/max"}\n'
           '  %ynn_fusion.5 = f32[4,4]{1,0} fusion(%relu.1), kind=kCustom, calls=%fused_computation.9\n'
           '  %ynn_fusion.6 = f32[4,4]{1,0} fusion(%ynn_fusion.5), kind=kCustom, calls=%fused_computation.9\n'
           '  ROOT %copy.3 = f32[4,4]{1,0} copy(%ynn_fusion.6)\n}\n')
    scopes = ps.op_scopes(hlo)
    assert ps.scope_of(scopes["ynn_fusion.5"]) == "phi_update"
    assert ps.scope_of(scopes["ynn_fusion.6"]) == "phi_update"
    assert "copy.3" not in scopes  # XLA's copies are counted on their own


def test_busy_time_is_the_union_of_overlapping_intervals():
    ops = [{"ts": 0.0, "dur": 10.0}, {"ts": 5.0, "dur": 10.0}, {"ts": 30.0, "dur": 5.0}, {"ts": 31.0, "dur": 1.0}]
    assert ps.busy_time(ops) == pytest.approx(20.0)  # [0, 15) and [30, 35)


def test_device_ops_reads_the_gpu_stream_lines_only():
    meta = [{"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/host:CPU"}},
            {"ph": "M", "pid": 2, "name": "process_name", "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "pid": 2, "tid": 7, "name": "thread_name", "args": {"name": "Stream #7(Compute)"}},
            {"ph": "M", "pid": 2, "tid": 9, "name": "thread_name", "args": {"name": "XLA Ops"}}]
    kernel = {"ph": "X", "pid": 2, "tid": 7, "ts": 1.0, "dur": 2.0, "name": "loop_fusion_3",
              "args": {"hlo_op": "loop_fusion.3"}}
    derived = {**kernel, "tid": 9}  # the same op again on a derived line
    host = {"ph": "X", "pid": 1, "tid": 1, "ts": 0.5, "dur": 4.0, "name": "Thunk", "args": {"hlo_op": "loop_fusion.3"}}
    ops, lines = ps.device_ops(meta + [kernel, derived, host])
    assert lines == ["Stream #7(Compute)"]
    assert [(o["hlo_op"], o["dur"]) for o in ops] == [("loop_fusion.3", 2.0)]


def test_a_real_cpu_trace_puts_the_scoped_work_in_its_scope(tmp_path):
    """A jitted loop whose heavy part is scoped `critic_update`: the summary, from a real trace and
    the compiled HLO, gives that scope most of the device time and counts every iteration."""

    @jax.jit
    def f(x):
        def body(c, _):
            with jax.named_scope("critic_update"):
                c = jnp.tanh(c @ c) * 0.5
            with jax.named_scope("act"):
                c = c + 1e-3
            return c, None

        return jax.lax.scan(body, x, None, length=20)[0]

    x = jnp.ones((128, 128)) * 0.01
    jax.block_until_ready(f(x))
    _, wall, events = ps.traced(lambda: f(x), str(tmp_path / "t"))
    ops, _ = ps.device_ops(events)
    assert ops, "the trace holds the program's operations"
    res = ps.summarise(ops, [], ps.op_scopes(f.lower(x).compile().as_text()), wall, steps=20)
    assert res["by_scope"]["critic_update"]["share_of_device_time"] > 0.5
    assert res["by_scope"]["critic_update"]["ops_per_step"] >= 1.0
    assert 0.0 < res["busy_fraction_of_wall"] <= 1.0 + 1e-6
