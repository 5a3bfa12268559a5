"""Networks and losses on hand-built batches: no environment, quick to compile."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from sfjax import config, tasks
from sfjax.config import Config, LossWeights
from sfjax.envs import reacher
from sfjax.learning import losses, networks
from sfjax.learning.agent import make_agent
from sfjax.learning.buffer import Transition

LIB = tasks.family("library", reacher.ENV)
D, K = 5, reacher.NUM_ACTIONS
CFG = Config(d=8, hidden=16, aux_hidden=8)
AGENT = make_agent(CFG, reacher.ENV, LIB, D)


def batch(seed, n=16):
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    next_obs = rng.uniform(-1, 1, (n, 4)).astype(np.float32)
    return Transition(jnp.asarray(obs), jnp.asarray(rng.integers(0, K, n), jnp.int32), jnp.asarray(next_obs),
                      jnp.asarray(rng.integers(0, D, n), jnp.int32), jnp.asarray(rng.uniform(0, 1, n), jnp.float32))


def test_shapes_and_phi_range():
    params = AGENT.init_params(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (32, 4)) * 5
    phi = AGENT.features(params, obs)
    psi = AGENT.successor_features(params, obs)
    assert phi.shape == (32, K, 8) and psi.shape == (32, D, K, 8) and params["w"].shape == (D, 8)
    assert float(jnp.abs(phi).max()) <= 1.0
    reward_agent = make_agent(dataclasses.replace(CFG, features="reward"), reacher.ENV, LIB, D)
    rparams = reward_agent.init_params(jax.random.PRNGKey(0))
    assert rparams["phi"] == {} and rparams["w"].shape == (D, D)
    assert reward_agent.successor_features(rparams, obs).shape == (32, D, K, D)


@pytest.mark.parametrize("forced", [True, False])
def test_forced_psi_is_phi_plus_gamma_n_and_unforced_psi_is_n(forced):
    """Psi of every head, the library's and fine-tuning's new ones, composed from the SF network's
    output N at random inputs (random N: its output layer re-drawn, not the zeros of a copy)."""
    agent = make_agent(dataclasses.replace(CFG, forced=forced, train="finetune"), reacher.ENV, LIB, 3)
    params = agent.new_skills(agent.init_params(jax.random.PRNGKey(0)))
    params["psi_new"] = agent.new_sf_net.init(jax.random.PRNGKey(4), jnp.zeros(K * CFG.d))
    obs = jax.random.normal(jax.random.PRNGKey(1), (6, 4))
    phi = AGENT.features(params, obs)  # (6, K, d)
    n = jnp.concatenate([agent.sf_net.apply(params["psi"], phi.reshape(6, -1)),
                         agent.new_sf_net.apply(params["psi_new"], phi.reshape(6, -1))], axis=1)
    expected = phi[:, None] + CFG.gamma * n if forced else n
    np.testing.assert_allclose(agent.successor_features(params, obs), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(agent.new_successor_features(params, obs), expected[:, D:], rtol=1e-5, atol=1e-6)


def test_reward_features_are_never_forced():
    """phi = [r_1..r_D](s, a, s') needs s': no forced Psi for the actions not taken."""
    assert not config.agent_configs(Config(), ["reward"])["reward"].forced
    assert not Config(features="reward", forced=True).forced and Config().forced


@pytest.mark.parametrize("detach, zero", [(1.0, True), (0.0, False)])
@pytest.mark.parametrize("forced", [True, False])
def test_sf_gradient_reaches_phi_only_when_attached(detach, zero, forced):
    """Detached, L_SF trains N alone (phi's own term in a forced Psi detached too); attached, its
    gradient reaches phi."""
    agent = make_agent(dataclasses.replace(CFG, forced=forced), reacher.ENV, LIB, D)
    params = agent.init_params(jax.random.PRNGKey(0))
    params["w"] = jax.random.normal(jax.random.PRNGKey(2), params["w"].shape)
    b = batch(0)

    def l_sf(p):
        phi = agent.transition_features(p, b)
        return losses.sf_loss(agent, p, params, phi, b, LossWeights(detach=detach))

    grads = jax.grad(l_sf)(params)
    phi_norm = optax.global_norm(grads["phi"])
    assert float(optax.global_norm(grads["psi"])) > 0
    assert (float(phi_norm) == 0.0) if zero else (float(phi_norm) > 1e-6)


def test_bellman_target_by_hand():
    rng = np.random.default_rng(3)
    B, d = 4, 3
    phi = rng.normal(size=(B, d)).astype(np.float32)
    psi_next = rng.normal(size=(B, D, K, d)).astype(np.float32)
    w = rng.normal(size=(D, d)).astype(np.float32)
    out = np.asarray(losses.bellman_target(jnp.asarray(phi), jnp.asarray(psi_next), jnp.asarray(w), 0.9))
    for b in range(B):
        for j in range(D):
            a_star = max(range(K), key=lambda a: float(psi_next[b, j, a] @ w[j]))
            np.testing.assert_allclose(out[b, j], phi[b] + 0.9 * psi_next[b, j, a_star], rtol=1e-5, atol=1e-6)


def test_reward_features_are_the_library_rewards():
    agent = make_agent(dataclasses.replace(CFG, features="reward"), reacher.ENV, LIB, D)
    b = batch(4)
    phi = agent.transition_features({}, b)
    for i in range(b.obs.shape[0]):
        np.testing.assert_allclose(phi[i], tasks.rewards(LIB, b.next_obs[i], reacher.ENV), rtol=1e-6)


def test_gpi_takes_the_max_over_skills_and_actions():
    psi = np.zeros((3, K, 2), np.float32)  # 3 skills
    psi[0, 4] = [1.0, 0.0]
    psi[1, 7] = [0.0, 2.0]
    psi[2, 1] = [5.0, 5.0]
    w = np.array([1.0, 1.0], np.float32)
    q = networks.gpi_values(jnp.asarray(psi), jnp.asarray(w), jnp.array([True, True, False]))
    assert int(jnp.argmax(q)) == 7 and float(q[7]) == 2.0 and float(q[4]) == 1.0
    q_all = networks.gpi_values(jnp.asarray(psi), jnp.asarray(w), jnp.ones(3, bool))
    assert int(jnp.argmax(q_all)) == 1 and float(q_all[1]) == 10.0


def probe_fit(agent, probe: Transition, steps: int = 3000) -> dict:
    """The agent's parameters after ``steps`` updates on one batch, the target copied every 100."""
    params = agent.init_params(jax.random.PRNGKey(5))
    weights = LossWeights(lambda_aux=0.0)
    update = jax.jit(lambda params, target, opt_state: agent.update(params, target, opt_state, probe, weights)[:2])
    opt_state, target = agent.optimizer.init(params), params
    for i in range(steps):
        if i % 100 == 0:
            target = params
        params, opt_state = update(params, target, opt_state)
    return params


def self_loop(s: jax.Array, rewards: jax.Array) -> Transition:
    """Every action a from s back to s, with reward rewards[a]."""
    n = len(rewards)
    return Transition(jnp.tile(s, (n, 1)), jnp.arange(n, dtype=jnp.int32), jnp.tile(s, (n, 1)), jnp.zeros(n, jnp.int32),
                      rewards)


PROBE_STATE = jnp.array([0.3, -0.4, 0.0, 0.0])


@pytest.mark.parametrize("features, forced", [("learnt", True), ("learnt", False), ("reward", False)])
def test_probe_psi_times_w_converges_to_true_q(features, forced):
    """A state that loops onto itself under every action: Q(s, a) = r / (1 - gamma) for every a."""
    lib = tasks.stack([tasks.goal_task(0.15, 0.0)])
    cfg = dataclasses.replace(CFG, features=features, gamma=0.5, learning_rate=3e-3, forced=forced)
    agent = make_agent(cfg, reacher.ENV, lib, 1)
    probe = self_loop(PROBE_STATE, jnp.full(K, tasks.reward(jax.tree.map(lambda x: x[0], lib), PROBE_STATE, reacher.ENV)))
    params = probe_fit(agent, probe)
    q = agent.successor_features(params, PROBE_STATE)[0] @ params["w"][0]
    np.testing.assert_allclose(q, float(probe.reward[0]) / (1 - agent.cfg.gamma), rtol=0.02)


@pytest.mark.parametrize("forced", [True, False])
def test_successor_features_converge_to_their_closed_form(forced):
    """The self-loop with action 0 the best (reward 1, the others 0.5): the greedy policy stays in s
    by action 0, so Psi(s, a) = phi(s, a) + gamma / (1 - gamma) phi(s, 0) for every a, phi the
    agent's own learnt features; forced or not, the SF vectors converge to it."""
    agent = make_agent(dataclasses.replace(CFG, gamma=0.5, learning_rate=3e-3, forced=forced), reacher.ENV, tasks.stack([tasks.goal_task(0.15, 0.0)]), 1)
    probe = self_loop(PROBE_STATE, jnp.where(jnp.arange(K) == 0, 1.0, 0.5))
    params = probe_fit(agent, probe)
    psi = agent.successor_features(params, PROBE_STATE)[0]  # (K, d)
    phi = agent.transition_features(params, probe)
    closed_form = phi + agent.cfg.gamma / (1 - agent.cfg.gamma) * phi[0]
    np.testing.assert_allclose(psi, closed_form, atol=0.02 * float(jnp.abs(closed_form).max()))
    np.testing.assert_allclose(psi @ params["w"][0], probe.reward + 1.0, rtol=0.02)  # Q = r_a + gamma V, V = 2


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="features"):
        Config(features="pixels")
    with pytest.raises(ValueError, match="multiple of eval_every"):
        Config(steps=1500, eval_every=1000)
    with pytest.raises(ValueError, match="unknown agent rainbow"):
        config.agent_configs(Config(), ["representation", "rainbow"])
