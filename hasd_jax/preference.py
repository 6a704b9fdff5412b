"""Preference learning inside the jitted loop (PEBBLE-style), as pure functions.

One feedback session = sample candidate segment pairs from the replay buffer, pick `queries` of them
(uniform, ensemble disagreement or entropy; the first session is always uniform), label them with
the teacher, append them to a fixed-capacity dataset (capacity = budget) and train the Bradley-Terry
reward ensemble for up to `max_epochs` epochs (early stop at `stop_accuracy` train accuracy).

A group with a budget axis (TrainConfig.budgets) builds its modules for its largest run's `queries`
(static shapes); a run that asks fewer passes its own count as `queries` to the functions below,
and then draws, selects and stores exactly what a run of its own with that many queries would.

`RewardModules.cfg` holds the static settings (sizes, selection, reward input); the numbers a run may
set on its own (lr, epochs, query window, pessimism, the teacher's) come with each call as `hp`, a
FeedbackConfig whose fields may be traced arrays (`hasd_jax.config.hyper`).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hasd_jax import networks, replay


@struct.dataclass
class PrefData:
    seg: jax.Array  # (Q, 2, L, in_dim): `reward_input` of both segments
    label: jax.Array  # (Q,): probability that segment 2 is preferred (0, 0.5 or 1)
    valid: jax.Array  # (Q,) bool: asked and not skipped
    count: jax.Array  # int32: queries asked so far (skipped ones count against the budget)


@struct.dataclass
class RewardState:
    params: Any
    opt: Any
    data: PrefData
    sessions: jax.Array  # int32: sessions done
    accuracy: jax.Array  # train accuracy after the last session
    epochs: jax.Array  # epochs run in the last session


@struct.dataclass
class RewardModules:
    net: Any = struct.field(pytree_node=False)  # shared-input ensemble (inference)
    train_net: Any = struct.field(pytree_node=False)  # per-member-input ensemble (training)
    teacher: Callable = struct.field(pytree_node=False)
    cfg: Any = struct.field(pytree_node=False)  # FeedbackConfig
    # some run of the group sets feedback.pessimism > 0: only then is the members' std computed (XLA then
    # fuses the mean differently, so a run at 0 beside them matches a run alone up to float rounding)
    pessimism: bool = struct.field(pytree_node=False, default=False)


def make_reward(cfg, teacher: Callable, pessimism: bool | None = None) -> RewardModules:
    """The ensemble's modules; `pessimism` (default: cfg.pessimism > 0) says whether any run subtracts
    the members' std."""
    return RewardModules(
        net=networks.reward_ensemble(cfg.ensemble, cfg.hidden),
        train_net=networks.reward_ensemble(cfg.ensemble, cfg.hidden, per_member_inputs=True),
        teacher=teacher,
        cfg=cfg,
        pessimism=bool(cfg.pessimism > 0) if pessimism is None else bool(pessimism),
    )


def reward_tx(hp) -> optax.GradientTransformation:
    return networks.flat_adam(hp.lr)


def init_reward(m: RewardModules, hp, key: jax.Array, in_dim: int) -> RewardState:
    cfg = m.cfg
    params = m.net.init(key, jnp.zeros((1, in_dim)))
    cap = cfg.budget
    data = PrefData(
        seg=jnp.zeros((cap, 2, cfg.segment, in_dim), jnp.float32),
        label=jnp.zeros((cap,), jnp.float32),
        valid=jnp.zeros((cap,), bool),
        count=jnp.zeros((), jnp.int32),
    )
    return RewardState(params=params, opt=reward_tx(hp).init(params), data=data, sessions=jnp.zeros((), jnp.int32),
                       accuracy=jnp.zeros(()), epochs=jnp.zeros((), jnp.int32))


def predict(m: RewardModules, params, x: jax.Array) -> jax.Array:
    """r_psi: the ensemble mean, for x = `reward_input(...)` of any leading shape."""
    return jnp.mean(m.net.apply(params, x)[..., 0], axis=0)


def policy_reward(m: RewardModules, hp, params, x: jax.Array) -> jax.Array:
    """The r_psi the policy is trained on: the ensemble mean, less `hp.pessimism` times the members'
    std (pessimism 0 is the mean exactly)."""
    members = m.net.apply(params, x)[..., 0]
    r = jnp.mean(members, axis=0)
    if not m.pessimism:
        return r
    return r - hp.pessimism * jnp.std(members, axis=0)


def input_dim(cfg, obs_dim: int, act_dim: int) -> int:
    """Width of r_psi's input under `cfg.reward_input`."""
    return obs_dim + act_dim if cfg.reward_input == "state_action" else obs_dim


def reward_input(cfg, obs: jax.Array, action: jax.Array, next_obs: jax.Array) -> jax.Array:
    """What r_psi reads of a transition: concat(s, a) (PEBBLE) or s' alone (`reward_input="next_state"`)."""
    return jnp.concatenate([obs, action], -1) if cfg.reward_input == "state_action" else next_obs


def segment_input(cfg, segs: dict) -> jax.Array:
    """`reward_input` of sampled segments (`replay.sample_segments`)."""
    return reward_input(cfg, segs["obs"], segs["action"], segs["next_obs"])


# ---------------------------------------------------------------------------------------------
# Bradley-Terry
def bt_logits(returns1: jax.Array, returns2: jax.Array) -> jax.Array:
    """Logits of the two-way choice: [sum r(sigma1), sum r(sigma2)]."""
    return jnp.stack([returns1, returns2], -1)


def bt_loss(logits: jax.Array, label: jax.Array) -> jax.Array:
    """Per-pair cross-entropy of P[sigma2 > sigma1] = softmax(logits)[1] against a soft label."""
    logp = jax.nn.log_softmax(logits, -1)
    return -((1.0 - label) * logp[..., 0] + label * logp[..., 1])


def segment_returns(m: RewardModules, params, seg: jax.Array, per_member: bool) -> jax.Array:
    """Summed predicted reward per segment and member: seg (..., 2, L, in) -> (E, ..., 2)."""
    net = m.train_net if per_member else m.net
    return jnp.sum(net.apply(params, seg)[..., 0], axis=-1)


# ---------------------------------------------------------------------------------------------
# Teacher
def teacher_returns(m: RewardModules, hp, feats: dict) -> jax.Array:
    """Myopic-weighted ground-truth return of each segment: feats (..., L, ...) -> (...)."""
    r = m.teacher(feats)
    length = r.shape[-1]
    w = hp.myopic_gamma ** (length - 1 - jnp.arange(length, dtype=jnp.float32))
    return jnp.sum(r * w, axis=-1)


def teacher_labels(key: jax.Array, ret1: jax.Array, ret2: jax.Array, cfg) -> tuple[jax.Array, jax.Array]:
    """BPref's scripted teacher: label = 1[R1 < R2] (ties go to sigma1), or with a finite `teacher_beta`
    a draw of Bernoulli(sigmoid(beta (R2 - R1))) (its rational teacher); then skip, equal, mistake.

    `cfg` (a FeedbackConfig) may hold a traced beta: then both labels are made and the run's is
    selected, each from the keys its own branch draws, so a run gets what a static beta gives it."""
    beta = cfg.teacher_beta
    hard = (ret1 < ret2).astype(jnp.float32)
    if isinstance(beta, (int, float)) and math.isinf(beta):
        label = hard
    else:
        k_flip, k_draw = jax.random.split(key)
        p2 = jax.nn.sigmoid(beta * (ret2 - ret1))
        drawn = (jax.random.uniform(k_draw, p2.shape) < p2).astype(jnp.float32)
        if isinstance(beta, (int, float)):
            label, key = drawn, k_flip
        else:
            label = jnp.where(jnp.isinf(beta), hard, drawn)
            key = jnp.where(jnp.isinf(beta), key, k_flip)
    flip = jax.random.uniform(key, label.shape) < cfg.mistake
    label = jnp.where(flip, 1.0 - label, label)
    label = jnp.where(jnp.abs(ret1 - ret2) < cfg.equal_threshold, 0.5, label)
    valid = jnp.maximum(ret1, ret2) > cfg.skip_threshold
    return label, valid


# ---------------------------------------------------------------------------------------------
# Query selection
def pool_size(cfg, queries):
    """Candidate pairs a session of `queries` queries draws: as many (uniform) or `candidates` times as many."""
    return queries * (1 if cfg.selection == "uniform" else cfg.candidates)


def select_queries(m: RewardModules, params, key: jax.Array, pairs_x: jax.Array, first: jax.Array,
                   queries: jax.Array | None = None) -> jax.Array:
    """Indices of `cfg.queries` pairs among the candidates (uniform on the first session), best first.

    `queries` (a run asking fewer): only the first `pool_size(queries)` candidates are scored, the pool
    a run of its own draws, so the first `queries` indices are that run's picks (random scores are
    prefix-stable: the same numbers a smaller draw gives) and the rest are not to be asked.
    """
    cfg = m.cfg
    k_rand, _ = jax.random.split(key)
    random_score = jax.random.uniform(k_rand, pairs_x.shape[:1])
    if cfg.selection == "uniform":
        score = random_score
    else:
        rets = segment_returns(m, params, pairs_x, per_member=False)  # (E, N, 2)
        p = jax.nn.softmax(rets, -1)
        if cfg.selection == "disagreement":
            score = jnp.std(p[..., 0], axis=0)
        else:  # entropy
            score = jnp.mean(-jnp.sum(p * jnp.log(p + 1e-12), -1), axis=0)
        score = jnp.where(first, random_score, score)
    if queries is not None:
        score = jnp.where(jnp.arange(score.shape[0]) < pool_size(cfg, queries), score, -jnp.inf)
    return jax.lax.top_k(score, cfg.queries)[1]


# ---------------------------------------------------------------------------------------------
# Reward training
def train_reward(m: RewardModules, hp, params, opt, data: PrefData, key: jax.Array):
    """Up to max_epochs full passes in minibatches, a separate permutation per member (PEBBLE).

    Stops early once the epoch's train accuracy (mean over members) exceeds stop_accuracy.
    """
    cfg = m.cfg
    cap, bsz, ens = data.label.shape[0], cfg.batch_size, cfg.ensemble
    n_valid = jnp.sum(data.valid)
    n_batches = (n_valid + bsz - 1) // bsz
    max_batches = (cap + bsz - 1) // bsz
    hard = data.label > 0.5

    def loss_fn(p, idx, mask):
        seg = data.seg[idx]  # (E, B, 2, L, in)
        rets = segment_returns(m, p, seg, per_member=True)  # (E, B, 2)
        ce = bt_loss(rets, data.label[idx])
        loss = jnp.sum(jnp.sum(ce * mask, -1) / jnp.maximum(jnp.sum(mask), 1.0))
        correct = jnp.sum(((rets[..., 1] > rets[..., 0]) == hard[idx]) * mask, -1)
        return loss, correct

    def epoch(carry):
        p, o, k, e, _ = carry
        k, kp = jax.random.split(k)
        noise = jax.random.uniform(kp, (ens, cap))
        perm = jnp.argsort(jnp.where(data.valid[None], noise, 2.0), axis=-1)  # valid ones first
        perm = jnp.pad(perm, ((0, 0), (0, max_batches * bsz - cap)))  # padding is masked out below

        def batch(b, inner):
            p, o, correct = inner
            idx = jax.lax.dynamic_slice_in_dim(perm, b * bsz, bsz, axis=1)
            mask = ((b * bsz + jnp.arange(bsz)) < n_valid).astype(jnp.float32)

            def step(args):
                p, o, correct = args
                (_, c), g = jax.value_and_grad(loss_fn, has_aux=True)(p, idx, mask)
                upd, o = reward_tx(hp).update(g, o, p)
                return optax.apply_updates(p, upd), o, correct + c

            return jax.lax.cond(b < n_batches, step, lambda a: a, (p, o, correct))

        p, o, correct = jax.lax.fori_loop(0, max_batches, batch, (p, o, jnp.zeros((ens,))))
        acc = jnp.mean(correct) / jnp.maximum(n_valid, 1)
        return p, o, k, e + 1, acc

    def keep_going(carry):
        return (carry[3] < hp.max_epochs) & (carry[4] <= hp.stop_accuracy) & (n_valid > 0)

    p, o, _, epochs, acc = jax.lax.while_loop(keep_going, epoch, (params, opt, key, jnp.zeros((), jnp.int32), jnp.zeros(())))
    return p, o, acc, epochs


def continue_key(key: jax.Array, epochs: jax.Array) -> jax.Array:
    """The key `train_reward`'s epoch loop holds after `epochs` epochs from `key` (it splits it once per
    epoch): a next call from it draws the permutations that one longer call would."""
    return jax.lax.fori_loop(0, epochs, lambda _, k: jax.random.split(k)[0], key)


def train_reward_for(m: RewardModules, hp, params, opt, data: PrefData, key: jax.Array, epochs: jax.Array):
    """`train_reward` for at most `epochs` epochs (in place of hp.max_epochs); returns its results and the
    key to go on from. Parts run in turn, each from the last one's params, opt and key, train as one call
    of their total does, up to a part that ends early (fewer epochs than asked, or its accuracy above
    stop_accuracy), where that call ends too: so a long offline fit can report progress between parts."""
    p, o, acc, done = train_reward(m, dataclasses.replace(hp, max_epochs=epochs), params, opt, data, key)
    return p, o, acc, done, continue_key(key, done)


def pair_agreement(m: RewardModules, hp, params, buf: replay.Replay, key: jax.Array, teacher: Callable,
                   pairs: int = 2048) -> dict[str, jax.Array]:
    """How well r_psi has learned the ground truth, on fresh segment pairs from the buffer's newest
    episodes (the distribution the teacher labels): the fraction of pairs that r_psi orders as `teacher`
    does (pairs the teacher ties are left out; chance is 0.5), and the correlation of the segment returns.

    The train accuracy only says that r_psi fits the labels it was given; this says whether it ranks
    unseen behaviour the way the preference does.
    """
    segs = replay.sample_segments(buf, key, 2 * pairs, m.cfg.segment, replay.window_episodes(buf, hp.query_window))
    pred = jnp.sum(predict(m, params, segment_input(m.cfg, segs)), -1)
    return ranking_agreement(pred, jnp.sum(teacher(segs["feats"]), -1))


def ranking_agreement(pred: jax.Array, true: jax.Array) -> dict[str, jax.Array]:
    """Segment returns (2P,) of a model and of the teacher, paired as [:P] against [P:]: the fraction of
    pairs the model orders as the teacher does (teacher ties left out, model ties count half) and the
    correlation of the returns (`pair_agreement`)."""
    pairs = pred.shape[0] // 2
    d_pred, d_true = pred[:pairs] - pred[pairs:], true[:pairs] - true[pairs:]
    ranked = jnp.abs(d_true) > 1e-6
    # a pair r_psi ties counts half, as its Bradley-Terry probability 0.5 does: a constant r_psi scores 0.5
    score = jnp.where(d_pred == 0, 0.5, (jnp.sign(d_pred) == jnp.sign(d_true)).astype(jnp.float32))
    agree = jnp.sum(jnp.where(ranked, score, 0.0)) / jnp.maximum(jnp.sum(ranked), 1)
    pc, tc = pred - jnp.mean(pred), true - jnp.mean(true)
    corr = jnp.sum(pc * tc) / jnp.sqrt(jnp.sum(pc**2) * jnp.sum(tc**2) + 1e-12)
    return {"rpsi_pair_agreement": agree, "rpsi_return_corr": corr}


def propose_queries(m: RewardModules, hp, s: RewardState, buf: replay.Replay, key: jax.Array,
                    queries: jax.Array | None = None):
    """Candidate pairs from the buffer, narrowed to `cfg.queries` by the selection rule.

    Returns x (Q, 2, L, in) = `reward_input` of both segments and their teacher features. With
    `queries` (a run asking fewer) the first `queries` rows are the pairs a run of its own would ask:
    segments are drawn i.i.d. and prefix-stable, and pair i is segments (i, pool + i) as in that
    run's draw of 2 x pool segments; the other rows are not to be asked (`add_labels`).
    """
    cfg = m.cfg
    k_seg, k_sel = jax.random.split(key)
    n_cand = pool_size(cfg, cfg.queries)
    pool = n_cand if queries is None else pool_size(cfg, queries)
    segs = replay.sample_segments(buf, k_seg, 2 * n_cand, cfg.segment, replay.window_episodes(buf, hp.query_window))
    second = jnp.arange(n_cand) + pool  # < 2N since pool <= N
    pair = lambda v: jnp.stack([v[:n_cand], v[second]], 1)  # noqa: E731  (2N, ...) -> (N, 2, ...)
    x = pair(segment_input(cfg, segs))  # (N, 2, L, in)
    idx = select_queries(m, s.params, k_sel, x, s.sessions == 0, queries)
    feats = jax.tree.map(lambda v: pair(v)[idx], segs["feats"])
    return x[idx], feats


def apply_labels(m: RewardModules, hp, s: RewardState, x: jax.Array, label: jax.Array, valid: jax.Array,
                 key: jax.Array, queries: jax.Array | None = None) -> RewardState:
    """Append a session's labelled pairs (from any teacher; the first `queries` of them, default all)
    and retrain the ensemble."""
    data = add_labels(s.data, x, label, valid, queries)
    params, opt, acc, epochs = train_reward(m, hp, s.params, s.opt, data, key)
    return s.replace(params=params, opt=opt, data=data, sessions=s.sessions + 1, accuracy=acc, epochs=epochs)


def feedback_session(m: RewardModules, hp, s: RewardState, buf: replay.Replay, key: jax.Array,
                     queries: jax.Array | None = None) -> RewardState:
    """Ask `queries` (default `cfg.queries`) new labels of the simulated teacher and retrain the
    reward ensemble."""
    k_prop, k_lab, k_train = jax.random.split(key, 3)
    x, feats = propose_queries(m, hp, s, buf, k_prop, queries)
    rets = teacher_returns(m, hp, feats)  # (Q, 2)
    label, valid = teacher_labels(k_lab, rets[:, 0], rets[:, 1], hp)
    return apply_labels(m, hp, s, x, label, valid, k_train, queries)


def add_labels(data: PrefData, seg: jax.Array, label: jax.Array, valid: jax.Array,
               asked: jax.Array | None = None) -> PrefData:
    """Append a session's labelled pairs at the dataset's write position (dropping what overflows).

    `asked` (default: all): only the first `asked` pairs were asked. The others are written as not
    valid and the write position advances by `asked`, so the next session overwrites them and the
    dataset holds exactly the labels of a run that asked `asked` per session.
    """
    n = label.shape[0]
    asked = n if asked is None else asked
    pos = data.count + jnp.arange(n)
    pos = jnp.where(pos < data.label.shape[0], pos, data.label.shape[0])  # out of range: dropped
    return data.replace(
        seg=data.seg.at[pos].set(seg, mode="drop"),
        label=data.label.at[pos].set(label, mode="drop"),
        valid=data.valid.at[pos].set(valid & (jnp.arange(n) < asked), mode="drop"),
        count=data.count + asked,
    )
