"""benchmarks.gpu_kernels: counting kernel launches per loop body of compiled HLO (the counting only;
compiling for a GPU needs JAX's CUDA plugin, which CI does not install), and train's packed metrics."""
import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import gpu_kernels
from hasd_jax import train

HLO = """HloModule m

%body (p: (s32[], f32[4])) -> (s32[], f32[4]) {
  %p = (s32[], f32[4]{0}) parameter(0)
  %i = s32[] get-tuple-element(%p), index=0
  %x = f32[4]{0} get-tuple-element(%p), index=1
  %f1 = f32[4]{0} fusion(%x), kind=kLoop, calls=%fc1, metadata={op_name="jit(f)/while/body/critic_update/add"}
  %c = f32[4]{0} copy(%f1)
  %k = s32[] constant(1)
  %f2 = (s32[], /*index=1*/f32[4]{0}) fusion(%i, %c), kind=kLoop, calls=%fc2, metadata={op_name="jit(f)/while/body/act/mul"}
  %n = s32[] get-tuple-element(%f2), index=0
  %y = f32[4]{0} call(%c), to_apply=%sub
  ROOT %t = (s32[], f32[4]{0}) tuple(%n, %y)
}

%sub (a: f32[4]) -> f32[4] {
  %a = f32[4]{0} parameter(0)
  ROOT %g = f32[4]{0} fusion(%a), kind=kLoop, calls=%fc3, metadata={op_name="jit(f)/while/body/sample/neg"}
}

ENTRY %main (q: (s32[], f32[4])) -> (s32[], f32[4]) {
  %q = (s32[], f32[4]{0}) parameter(0)
  ROOT %w = (s32[], /*index=1*/f32[4]{0}) while(%q), condition=%cond, body=%body
}
"""


def test_launches_per_loop_body_known_answer():
    """Fusions, copies and the fusions of called computations count; tuple plumbing and constants do not."""
    rows = gpu_kernels.loop_bodies(HLO)
    assert len(rows) == 1 and rows[0]["body"] == "body" and rows[0]["in"] == "main"
    assert rows[0]["launches"] == 4
    assert rows[0]["by_scope"] == {"critic_update": 1, "copy": 1, "act": 1, "sample": 1}


NESTED = """HloModule n

%inner (p: (s32[], f32[4])) -> (s32[], f32[4]) {
  %p = (s32[], f32[4]{0}) parameter(0)
  %x = f32[4]{0} get-tuple-element(%p), index=1
  %i = s32[] get-tuple-element(%p), index=0
  %f1 = f32[4]{0} fusion(%x), kind=kLoop, calls=%fc1, metadata={op_name="jit(f)/while/body/env_step/while/body/add"}
  %f2 = f32[4]{0} fusion(%f1), kind=kLoop, calls=%fc2, metadata={op_name="jit(f)/while/body/env_step/while/body/mul"}
  ROOT %t = (s32[], f32[4]{0}) tuple(%i, %f2)
}

%cond (c: (s32[], f32[4])) -> pred[] {
  %c = (s32[], f32[4]{0}) parameter(0)
  ROOT %lt = pred[] fusion(%c), kind=kLoop, calls=%fc4, metadata={op_name="jit(f)/while/body/env_step/while/cond/lt"}
}

%outer (q: (s32[], f32[4])) -> (s32[], f32[4]) {
  %q = (s32[], f32[4]{0}) parameter(0)
  %w = (s32[], f32[4]{0}) while(%q), condition=%cond, body=%inner, backend_config={"known_trip_count":{"n":"9"}}
  %y = f32[4]{0} get-tuple-element(%w), index=1
  %g = f32[4]{0} fusion(%y), kind=kLoop, calls=%fc3, metadata={op_name="jit(f)/while/body/critic_update/neg"}
  %j = s32[] get-tuple-element(%w), index=0
  ROOT %t = (s32[], f32[4]{0}) tuple(%j, %g)
}

ENTRY %main (r: (s32[], f32[4])) -> (s32[], f32[4]) {
  %r = (s32[], f32[4]{0}) parameter(0)
  ROOT %o = (s32[], f32[4]{0}) while(%r), condition=%cond, body=%outer
}
"""


def test_inner_loops_count_once_per_iteration_known_answer():
    """A while inside the step (the rooms' physics substeps) runs its body and condition once per
    iteration of its known trip count: 9 x (2 + 1) launches and 9 iterations, plus the outer body's own one."""
    outer = next(r for r in gpu_kernels.loop_bodies(NESTED) if r["body"] == "outer")
    assert outer["launches"] == 2 and outer["by_scope"] == {"critic_update": 1, "<while>": 1}
    assert outer["launches_with_inner_loops"] == 1 + 9 * 3
    assert outer["by_scope_with_inner_loops"] == {"env_step": 27, "critic_update": 1}
    assert outer["inner_loop_iterations"] == 9 and outer["inner_loops_of_unknown_trip_count"] == 0
    unknown = NESTED.replace(', backend_config={"known_trip_count":{"n":"9"}}', "")
    outer = next(r for r in gpu_kernels.loop_bodies(unknown) if r["body"] == "outer")
    assert outer["launches_with_inner_loops"] == 1 + 3 and outer["inner_loops_of_unknown_trip_count"] == 1


def test_loop_bodies_of_a_compiled_scan():
    """On XLA CPU's own compiled HLO: the scan's while body is found and its work is counted."""
    def f(x):
        return jax.lax.scan(lambda c, _: (jnp.tanh(c) * 2.0 + 1.0, None), x, None, length=5)[0]

    rows = gpu_kernels.loop_bodies(jax.jit(f).lower(jnp.ones(8)).compile().as_text())
    assert rows and max(r["launches"] for r in rows) >= 1


def test_packed_metrics_round_trip_through_a_scan():
    """train's per-step metrics leave the scan as one stacked array and come back unchanged."""
    def step(c, _):
        m = {"loss": c * 2.0, "vec": jnp.stack([c, -c], -1), "count": jnp.ones((3,), jnp.int32),
             "nested": {"entropy": c + 1.0}}
        packed, meta = train._pack_metrics(m)
        layout[:] = [meta]
        return c + 1.0, packed

    layout = []
    _, packed = jax.lax.scan(step, jnp.zeros(3), None, length=4)
    assert packed["floats"].shape == (4, 3, 4)  # loss, vec (2), entropy: one output per step
    m = train._unpack_metrics(packed, layout[0])
    t = np.arange(4.0)[:, None] * np.ones((4, 3))
    np.testing.assert_allclose(m["loss"], 2 * t)
    np.testing.assert_allclose(m["vec"], np.stack([t, -t], -1))
    np.testing.assert_allclose(m["nested"]["entropy"], t + 1)
    assert m["count"].dtype == jnp.int32 and m["count"].shape == (4, 3)


def test_traffic_per_loop_body_known_answer():
    """Bytes per launch: result and operands in full (a fusion of f32[4] from f32[4]: 32 B); a tuple result
    counts each of its arrays; a called computation's launches count with its own operands' shapes."""
    comps = gpu_kernels.computations(HLO)
    from benchmarks.profile_step import op_scopes

    assert gpu_kernels.traffic(comps, "body", op_scopes(HLO)) == {"act": 4 + 16 + 4 + 16, "critic_update": 32,
                                                                  "copy": 32, "sample": 32}


BUFFER = """HloModule b

%body (p: (s32[], f32[1024], f32[4])) -> (s32[], f32[1024], f32[4]) {
  %p = (s32[], f32[1024]{0}, f32[4]{0}) parameter(0)
  %i = s32[] get-tuple-element(%p), index=0
  %buf = f32[1024]{0} get-tuple-element(%p), index=1
  %x = f32[4]{0} get-tuple-element(%p), index=2
  %loop_gather_fusion = f32[4]{0} fusion(%buf, %i), kind=kLoop, calls=%g, metadata={op_name="jit(f)/while/body/sample/gather"}
  %input_reduce_fusion = f32[] fusion(%buf), kind=kInput, calls=%r, metadata={op_name="jit(f)/while/body/critic_update/reduce_sum"}
  %loop_dynamic_update_slice_fusion = f32[1024]{0} fusion(%buf, %x, %i), kind=kLoop, calls=%u, metadata={op_name="jit(f)/while/body/buffer_write/dynamic_update_slice"}
  ROOT %t = (s32[], f32[1024]{0}, f32[4]{0}) tuple(%i, %loop_dynamic_update_slice_fusion, %loop_gather_fusion)
}

ENTRY %main (q: (s32[], f32[1024], f32[4])) -> (s32[], f32[1024], f32[4]) {
  %q = (s32[], f32[1024]{0}, f32[4]{0}) parameter(0)
  ROOT %w = (s32[], f32[1024]{0}, f32[4]{0}) while(%q), condition=%cond, body=%body
}
"""


def test_traffic_counts_partial_reads_of_a_buffer():
    """A gather reads of the 4 KB buffer what it returns (16 B, plus its 4 B index); a reduction reads all
    of it; an in-place update moves its 16 B update and 4 B index twice, not the buffer."""
    comps = gpu_kernels.computations(BUFFER)
    from benchmarks.profile_step import op_scopes

    assert gpu_kernels.traffic(comps, "body", op_scopes(BUFFER)) == {"sample": 16 + 16 + 4, "critic_update": 4 + 4096,
                                                                    "buffer_write": 2 * (16 + 4)}
    assert gpu_kernels.shape_bytes("(s32[], f32[256,75]{1,0}, pred[3])") == 4 + 4 * 256 * 75 + 3
