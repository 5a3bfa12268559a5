"""Networks and losses on hand-built batches: no environment, quick to compile."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from sfjax import config, losses, networks, tasks
from sfjax.agent import make_agent
from sfjax.buffer import Transition
from sfjax.config import Config, LossWeights
from sfjax.envs import reacher

LIB = tasks.family("library")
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


@pytest.mark.parametrize("detach, zero", [(1.0, True), (0.0, False)])
def test_sf_gradient_reaches_phi_only_when_attached(detach, zero):
    params = AGENT.init_params(jax.random.PRNGKey(0))
    params["w"] = jax.random.normal(jax.random.PRNGKey(2), params["w"].shape)
    b = batch(0)

    def l_sf(p):
        phi = AGENT.transition_features(p, b)
        return losses.sf_loss(AGENT, p, params, phi, b, LossWeights(detach=detach))

    grads = jax.grad(l_sf)(params)
    phi_norm = optax.global_norm(grads["phi"])
    assert float(optax.global_norm(grads["psi"])) > 0
    assert (float(phi_norm) == 0.0) if zero else (float(phi_norm) > 1e-6)


def test_forced_bellman_target_by_hand():
    rng = np.random.default_rng(3)
    B, d = 4, 3
    phi = rng.normal(size=(B, d)).astype(np.float32)
    psi_next = rng.normal(size=(B, D, K, d)).astype(np.float32)
    w = rng.normal(size=(D, d)).astype(np.float32)
    out = np.asarray(losses.forced_bellman_target(jnp.asarray(phi), jnp.asarray(psi_next), jnp.asarray(w), 0.9))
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


@pytest.mark.parametrize("features", ["learnt", "reward"])
def test_probe_psi_times_w_converges_to_true_q(features):
    """A state that loops onto itself under every action: Q(s, a) = r / (1 - gamma) for every a."""
    lib = tasks.stack([tasks.goal_task(0.15, 0.0)])
    agent = make_agent(dataclasses.replace(CFG, features=features, gamma=0.5, learning_rate=3e-3), reacher.ENV, lib, 1)
    s = jnp.array([0.3, -0.4, 0.0, 0.0])
    n = K
    probe = Transition(jnp.tile(s, (n, 1)), jnp.arange(n, dtype=jnp.int32), jnp.tile(s, (n, 1)), jnp.zeros(n, jnp.int32),
                       jnp.full(n, tasks.reward(jax.tree.map(lambda x: x[0], lib), s, reacher.ENV)))
    true_q = float(probe.reward[0]) / (1 - agent.cfg.gamma)
    params = agent.init_params(jax.random.PRNGKey(5))
    weights = LossWeights(lambda_aux=0.0)
    update = jax.jit(lambda params, target, opt_state: agent.update(params, target, opt_state, probe, weights)[:2])

    opt_state, target = agent.optimizer.init(params), params
    for i in range(3000):
        if i % 100 == 0:
            target = params
        params, opt_state = update(params, target, opt_state)
    psi = agent.successor_features(params, s)[0]
    q = psi @ params["w"][0]
    np.testing.assert_allclose(q, true_q, rtol=0.02)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="features"):
        Config(features="pixels")
    with pytest.raises(ValueError, match="multiple of eval_every"):
        Config(steps=1500, eval_every=1000)
    with pytest.raises(ValueError, match="unknown agent rainbow"):
        config.agent_configs(Config(), ["representation", "rainbow"])
