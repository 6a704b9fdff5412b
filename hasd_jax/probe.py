"""The collapse probe: what a trained run's r_psi and phi reward along straight full-speed rays.

A skill that fully maximised HaSD's return alpha * R_psi + R_DSD from the start would pick one
heading per z. Scoring one straight ray per heading with the final reward model and phi shows, with
no policy in the way, which headings that return favours:

- the ground truth rates every ray that misses the hazards the same (Nav2D's teacher scores distance
  and speed only), so r_psi's spread over those *safe* rays is a false preference, to be compared with
  its hazard gap (mean return over safe rays less the mean over rays through a hazard);
- R_DSD = (phi(s_T) - phi(s_0))^T z telescopes: its range over headings is what diversity can pay;
- the argmax over rays of alpha * R_psi + R_DSD for z around the circle gives the distinct headings a
  skill set would keep, and their share through hazards. A few headings at the run's alpha while
  alpha = 0 keeps almost all is the collapse, read off the final models.

Envs offer the probe with `heading_action(theta)` (the action of a straight full-speed move) and a fixed
start; the others are not probed.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import preference, reward_scale
from hasd_jax.skills import encoder

# (z (K, z_dim), alpha) -> (H, K): each ray's return for each skill under a run's `scale.mode`
Scorer = Callable[[np.ndarray, float], np.ndarray]

HEADINGS = 180
Z_DIRECTIONS = 360
# alpha * R_psi + R_DSD's choices are also reported over these alphas (the run's own is added)
SWEEP_ALPHAS = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
AHASD_ALPHA = 0.2  # alpha-HaSD's headline: the paper's HaSD alpha


def probe_supported(env: Any) -> bool:
    """Straight rays make sense: the env maps a heading to an action and starts at a fixed point."""
    return hasattr(env, "heading_action") and not getattr(env, "random_start", False)


def cast_rays(env: Any, headings: int = HEADINGS) -> dict[str, np.ndarray]:
    """One full-speed straight episode per heading theta_h = 2 pi h / H from the env's start:
    obs (H, T+1, obs_dim), action (H, T, act_dim), pos (H, T+1, 2), gt_return (H,), hazard_steps (H,)."""
    theta = jnp.arange(headings, dtype=jnp.float32) * (2 * jnp.pi / headings)
    T = int(env.episode_length)

    def ray(th):
        action = env.heading_action(th)
        s0 = env.reset(jax.random.PRNGKey(0))

        def body(s, _):
            s = env.step(s, action)
            return s, (s.obs, s.info["pos"], s.reward, s.info["cost"])

        _, (obs, pos, reward, cost) = jax.lax.scan(body, s0, None, length=T)
        return {"obs": jnp.concatenate([s0.obs[None], obs]), "pos": jnp.concatenate([s0.info["pos"][None], pos]),
                "action": jnp.broadcast_to(action, (T,) + action.shape), "gt_return": jnp.sum(reward),
                "hazard_steps": jnp.sum(cost)}

    out = jax.device_get(jax.jit(jax.vmap(ray))(theta))
    out["heading"] = np.asarray(theta)
    return out


def ray_returns(trainer: Any, hp: Any, reward_params: Any, phi_params: Any,
                rays: dict) -> tuple[np.ndarray | None, np.ndarray]:
    """(R_psi (H,) under the policy's r_psi, or None without a reward model; k (phi(s_T) - phi(s_0)) (H, z_dim),
    with k = skill.dsd_scale, the weight the policy's reward gives r_DSD; `hp` is the run's config)."""
    obs = jnp.asarray(rays["obs"])
    ends = encoder.phi_input(trainer.phi_m, jnp.stack([obs[:, 0], obs[:, -1]], 1))
    phi = trainer.phi_m.net.apply(phi_params, ends)
    dphi = hp.skill.dsd_scale * np.asarray(phi[:, 1] - phi[:, 0])
    if reward_params is None:
        return None, dphi
    x = preference.reward_input(trainer.cfg.feedback, obs[:, :-1], jnp.asarray(rays["action"]), obs[:, 1:])
    r_psi = np.asarray(jnp.sum(preference.policy_reward(trainer.rew_m, hp.feedback, reward_params, x), -1))
    return r_psi, dphi


def ray_scorer(trainer: Any, hp: Any, reward_params: Any, phi_params: Any, scale_state: Any,
               rays: dict) -> Scorer | None:
    """The run's return of every ray for skills z under its `scale.mode` (`hasd_jax.reward_scale.combine`
    step by step, summed over the ray), or None under raw and metra, whose return is the linear
    alpha R_psi + R_DSD that `chosen_headings` computes from the ray sums."""
    mode = trainer.scale_mode
    if mode in ("raw", "metra") or reward_params is None:
        return None
    obs = jnp.asarray(rays["obs"])
    phi = trainer.phi_m.net.apply(phi_params, encoder.phi_input(trainer.phi_m, obs))  # (H, T+1, z_dim)
    steps_dphi = phi[:, 1:] - phi[:, :-1]
    x = preference.reward_input(trainer.cfg.feedback, obs[:, :-1], jnp.asarray(rays["action"]), obs[:, 1:])
    steps_psi = preference.policy_reward(trainer.rew_m, hp.feedback, reward_params, x)  # (H, T)
    sc = hp.scale

    def score(z: np.ndarray, alpha: float) -> np.ndarray:
        dsd = jnp.einsum("htd,kd->htk", steps_dphi, jnp.asarray(z, jnp.float32))
        r = reward_scale.combine(mode, scale_state, steps_psi[..., None], dsd, jnp.float32(alpha),
                                 jnp.float32(hp.skill.dsd_scale), sc.threshold, sc.momentum)
        return np.asarray(jnp.sum(r, axis=1))

    return score


def z_directions(z_dim: int, num: int = Z_DIRECTIONS, unit: bool = False) -> np.ndarray:
    """`num` skills of the prior's mean norm (1 for a unit-length prior), evenly around the circle
    (z_dim 2) or random directions."""
    norm = 1.0 if unit else math.sqrt(2) * math.exp(math.lgamma((z_dim + 1) / 2) - math.lgamma(z_dim / 2))  # E|z|
    if z_dim == 2:
        a = np.arange(num) * (2 * np.pi / num)
        u = np.stack([np.cos(a), np.sin(a)], -1)
    else:
        u = np.random.default_rng(0).normal(size=(num, z_dim))
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return norm * u


def chosen_headings(r_psi: np.ndarray | None, dphi: np.ndarray, z: np.ndarray, alpha: float,
                    scorer: Scorer | None = None) -> np.ndarray:
    """Index of the ray each z picks: argmax_h alpha * R_psi[h] + (phi(s_T) - phi(s_0))[h]^T z, or of
    the run's own return under its scale mode (`scorer`, see `ray_scorer`)."""
    if scorer is not None:
        return np.argmax(scorer(z, alpha), axis=0)
    score = dphi @ z.T  # (H, K)
    if r_psi is not None and alpha:
        score = score + alpha * r_psi[:, None]
    return np.argmax(score, axis=0)


def choice_summary(chosen: np.ndarray, through_hazard: np.ndarray) -> dict[str, float]:
    """Distinct headings picked and the share of z whose pick crosses a hazard."""
    return {"headings": int(len(np.unique(chosen))), "hazard_share": float(np.mean(through_hazard[chosen]))}


def probe_metrics(rays: dict, r_psi: np.ndarray | None, dphi: np.ndarray, alpha: float,
                  alphas: tuple[float, ...] = SWEEP_ALPHAS, scorer: Scorer | None = None,
                  unit_z: bool = False) -> dict[str, Any]:
    """The probe's numbers for a run at `alpha`: flat `probe_*` keys plus `probe_per_alpha` (`scorer`:
    the run's return under its scale mode; `unit_z`: its skills are unit-length)."""
    hazard = np.asarray(rays["hazard_steps"]) > 0
    safe = ~hazard
    z = z_directions(dphi.shape[-1], unit=unit_z)
    dsd = dphi @ z.T  # (H, K)
    gt = np.asarray(rays["gt_return"], np.float64)
    out: dict[str, Any] = {
        "probe_alpha": float(alpha),
        "probe_rays": int(len(gt)),
        "probe_hazard_rays": int(hazard.sum()),
        "probe_gt_safe_range": float(np.ptp(gt[safe])) if safe.any() else float("nan"),
        "probe_gt_hazard_gap": _gap(gt, hazard),
        "probe_dsd_range": float(np.mean(np.ptp(dsd, axis=0))),
    }
    if r_psi is not None:
        r = np.asarray(r_psi, np.float64)
        out.update({
            "probe_rpsi_safe_std": float(np.std(r[safe])) if safe.any() else float("nan"),
            "probe_rpsi_safe_range": float(np.ptp(r[safe])) if safe.any() else float("nan"),
            "probe_rpsi_hazard_gap": _gap(r, hazard),
        })
    head = choice_summary(chosen_headings(r_psi, dphi, z, alpha, scorer), hazard)
    out.update({f"probe_{k}": v for k, v in head.items()})
    sweep = sorted(set(alphas) | {float(alpha)}) if r_psi is not None else [0.0]
    out["probe_per_alpha"] = {f"{a:g}": choice_summary(chosen_headings(r_psi, dphi, z, a, scorer), hazard)
                              for a in sweep}
    return out


def _gap(values: np.ndarray, hazard: np.ndarray) -> float:
    """Mean over safe rays less the mean over rays through a hazard (NaN without both kinds)."""
    if hazard.all() or not hazard.any():
        return float("nan")
    return float(np.mean(values[~hazard]) - np.mean(values[hazard]))
