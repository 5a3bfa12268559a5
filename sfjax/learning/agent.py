"""An SF agent resolved once from its config: networks, features, what learns, the optimiser.

``make_agent`` is the one place that reads ``cfg.features`` (learnt or reward features) and
``cfg.train`` (which parameter groups learn); everything downstream reads the Agent's fields:
- ``learns``: the parameter groups the optimiser updates and the loss trains, one of
  {"phi", "aux", "psi", "w"} (library, learnt features), {"psi", "w"} (library, reward
  features), {"w"} (transfer) or {"w", "psi_new"} (transfer with fine-tuning);
- ``transition_features`` and ``sf_input``: phi(s, a) and what Psi reads, by feature kind;
- ``update``: one gradient step of the loss of ``sfjax.learning.losses`` with the optimiser built once.
The env is a value (``sfjax.envs.base.Env``): the agent reads its sizes, never steps it.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sfjax import tasks as tasks_lib
from sfjax.config import Config, LossWeights
from sfjax.envs.base import Env
from sfjax.learning import linalg, losses, networks
from sfjax.learning.buffer import Transition

Policy = Callable[[jax.Array, jax.Array], jax.Array]  # (obs, key) -> action

LEARNS = {"all": {"phi", "aux", "psi", "w"}, "w": {"w"}, "finetune": {"w", "psi_new"}}


@dataclasses.dataclass(frozen=True, eq=False)  # compared by value (``value``): a static argument of jit
class Agent:
    cfg: Config
    env: Env
    library: tasks_lib.Task  # the skills' tasks (reward features are their rewards)
    num_tasks: int  # rows of w: the tasks acted on
    d: int  # feature dimension
    learns: frozenset[str]
    sf_net: networks.SFNet  # the library's skills
    new_sf_net: networks.SFNet  # one new skill per task, present when "psi_new" learns
    feature_net: networks.FeatureNet | None  # None for reward features
    aux_net: networks.AuxHeads | None
    init_features: Callable[[jax.Array, jax.Array], dict]  # (key phi, key aux) -> {"phi", "aux"}, empty for reward features
    transition_features: Callable[[dict, Transition], jax.Array]  # (params, batch) -> phi(s, a): (B, d)
    sf_input: Callable[..., jax.Array]  # (params, obs, detach) -> what Psi reads
    optimizer: optax.GradientTransformation
    fits_w_by_lstsq: bool = False  # cfg.w_fit == "lstsq": w from running sums, not the optimiser

    @functools.cached_property  # computed once: jit hashes its static arguments on every call
    def value(self) -> tuple:
        """What the agent is, all the rest derived from it: its config, env and number of tasks, and
        its skills' tasks (their rewards where reward features read them, their shape otherwise).
        Agents of one value act and learn alike, so jit's cache serves one for the other."""
        skills = tuple(np.asarray(x).tobytes() for x in jax.tree.leaves(self.library)) if self.reads_library_rewards else ()
        return self.cfg, self.env, self.num_tasks, tasks_lib.shape(self.library), skills

    def __eq__(self, other) -> bool:
        return isinstance(other, Agent) and self.value == other.value

    def __hash__(self) -> int:
        return hash(self.value)

    @property
    def num_skills(self) -> int:
        return tasks_lib.num_tasks(self.library)

    @property
    def reads_library_rewards(self) -> bool:
        """Reward features are the library's rewards; learnt features use its number of skills alone."""
        return self.feature_net is None

    @property
    def num_heads(self) -> int:
        """Skills GPI may choose from: the library's, then the new ones when fine-tuning."""
        return self.num_skills + (self.num_tasks if "psi_new" in self.learns else 0)

    def init_params(self, key: jax.Array) -> dict:
        k_phi, k_aux, k_psi = jax.random.split(key, 3)
        params = {**self.init_features(k_phi, k_aux), "w": jnp.zeros((self.num_tasks, self.d))}
        params["psi"] = self.sf_net.init(k_psi, self.sf_input(params, jnp.zeros(self.env.obs_dim)))
        return params

    def features(self, params: dict, obs: jax.Array) -> jax.Array:
        """phi(s, .) of learnt features: (..., K, d)."""
        return self.feature_net.apply(params["phi"], obs)

    def new_skills(self, params: dict) -> dict:
        """params with "psi_new": one new skill per task, each a copy of library skill 0 (body and
        head), so that GPI over the library and the copies starts as GPI over the library (a
        copy's values are already in the max, up to the rounding of its own matmul): the
        jump-start. Works with leading seed axes."""
        return {**params, "psi_new": self.sf_net.copies_of_skill_0(params["psi"], self.num_tasks)}

    def _psi(self, n: jax.Array, x: jax.Array) -> jax.Array:
        """Psi from the SF network's output n (..., skills, K, d) at its input x: forced (cfg.forced),
        phi(s, .) + gamma n, phi entering as x holds it (by the agent's detach); otherwise n itself."""
        if not self.cfg.forced:
            return n
        phi = x.reshape(*x.shape[:-1], 1, self.env.num_actions, self.d)  # x: phi(s, .) flattened
        return phi + self.cfg.gamma * n

    def new_successor_features(self, params: dict, obs: jax.Array) -> jax.Array:
        """Psi of the new skills that fine-tuning trains, one per task: (..., N, K, d)."""
        x = self.sf_input(params, obs)
        return self._psi(self.new_sf_net.apply(params["psi_new"], x), x)

    def successor_features(self, params: dict, obs: jax.Array, detach: jax.Array = 1.0) -> jax.Array:
        """Psi_j(s, .) for every library skill, then every new skill when fine-tuning: (..., heads, K, d).
        Everything that reads Psi (acting, GPI, the losses, the measurements, ``show``) reads it here."""
        x = self.sf_input(params, obs, detach)
        n = self.sf_net.apply(params["psi"], x)
        if "psi_new" in self.learns:
            n = jnp.concatenate([n, self.new_sf_net.apply(params["psi_new"], x)], axis=-3)
        return self._psi(n, x)

    def gpi_action(self, params: dict, obs: jax.Array, w: jax.Array, skill_mask: jax.Array,
                   key: jax.Array, epsilon: jax.Array) -> jax.Array:
        """Epsilon-greedy argmax_a max_j Psi_j(s, a)^T w over the skills ``skill_mask`` allows."""
        k_eps, k_rand = jax.random.split(key)
        greedy = jnp.argmax(networks.gpi_values(self.successor_features(params, obs), w, skill_mask))
        explore = jax.random.uniform(k_eps) < epsilon
        return jnp.where(explore, jax.random.randint(k_rand, (), 0, self.env.num_actions), greedy)

    def annotate(self, params: dict, skill_mask: jax.Array, task: jax.Array, obs: jax.Array, actions: jax.Array,
                 next_obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        """One episode of task ``task`` explained step by step, obs and next_obs (T, obs_dim), actions
        (T,): the reward prediction phi(s, a)^T w and the skill GPI's argmax went through (the
        allowed j of highest Psi_j(s, a)^T w at the action taken), -1 where the task may use one
        skill only. Both (T,)."""
        w = params["w"][task]
        batch = Transition(obs, actions, next_obs, jnp.full(actions.shape, task), jnp.zeros(actions.shape))
        q = networks.skill_values(self.successor_features(params, obs), w, skill_mask[task])  # (T, heads, K)
        skill = jnp.argmax(jnp.take_along_axis(q, actions[:, None, None], axis=2)[..., 0], axis=1)
        return self.transition_features(params, batch) @ w, jnp.where(skill_mask[task].sum() > 1, skill, -1)

    def policy(self, params: dict, skill_mask: jax.Array, task: jax.Array, epsilon: jax.Array) -> Policy:
        """The policy of task ``task``: w = params["w"][task], over the skills skill_mask[task] allows."""
        return lambda obs, key: self.gpi_action(params, obs, params["w"][task], skill_mask[task], key, epsilon)

    def init_w_stats(self):
        """The running sums of the lstsq fit of w: (sum phi phi^T, sum phi r) per task, or None."""
        if not self.fits_w_by_lstsq:
            return None
        return jnp.zeros((self.num_tasks, self.d, self.d)), jnp.zeros((self.num_tasks, self.d))

    def fit_w(self, params: dict, stats, transition: Transition) -> tuple[dict, tuple]:
        """Add one transition (of task transition.task) to the sums and solve that task's ridge
        regression: w_task = (sum phi phi^T + ridge I)^-1 sum phi r, a d x d system."""
        phi = self.transition_features(params, jax.tree.map(lambda x: x[None], transition))[0]
        task = transition.task
        a, b = stats
        a, b = a.at[task].add(jnp.outer(phi, phi)), b.at[task].add(phi * transition.reward)
        w_task = linalg.spd_solve(a[task] + self.cfg.ridge * jnp.eye(self.d), b[task])
        # features that barely vary make the sums near-singular, and a float32 Cholesky of them can
        # meet a non-positive pivot (seen at d = 32 without auxiliary tasks): the task keeps its w'
        w_task = jnp.where(jnp.all(jnp.isfinite(w_task)), w_task, params["w"][task])
        return {**params, "w": params["w"].at[task].set(w_task)}, (a, b)

    def update(self, params: dict, target: dict, opt_state: optax.OptState, batch: Transition,
               weights: LossWeights) -> tuple[dict, optax.OptState, jax.Array]:
        """One gradient step: (params, opt_state, [L_r, L_aux, L_SF])."""
        grads, parts = jax.grad(losses.total_loss, argnums=1, has_aux=True)(self, params, target, batch, weights)
        updates, opt_state = self.optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, parts


def identity_mask(n: int) -> jax.Array:
    """Each task by its own skill alone (a library, or a learner from scratch)."""
    return jnp.eye(n, dtype=bool)


def gpi_mask(agent: Agent) -> jax.Array:
    """GPI over every library skill, and each task's own new skill where fine-tuning added them."""
    mask = jnp.ones((agent.num_tasks, agent.num_skills), bool)
    if agent.num_heads > agent.num_skills:
        mask = jnp.concatenate([mask, identity_mask(agent.num_tasks)], axis=1)
    return mask


MASKS = ("own", "gpi")  # which skills a task's policy may use: its own skill alone, or GPI over them


def skill_mask(agent: Agent, kind: str) -> jax.Array:
    """The mask of ``kind`` (MASKS) for ``agent``: (num_tasks, num_heads)."""
    if kind not in MASKS:
        raise ValueError(f"unknown skill mask {kind!r}; choose from {', '.join(MASKS)}")
    return identity_mask(agent.num_tasks) if kind == "own" else gpi_mask(agent)


def make_agent(cfg: Config, env: Env, library: tasks_lib.Task, num_tasks: int) -> Agent:
    num_skills, k = tasks_lib.num_tasks(library), env.num_actions
    if cfg.features == "reward":
        d = num_skills
        feature_net = aux_net = None
        learns = LEARNS[cfg.train] - {"phi", "aux"}

        def init_features(k_phi, k_aux):
            return {"phi": {}, "aux": {}}

        def transition_features(params, batch):
            return networks.reward_features(library, batch.next_obs, env)

        def sf_input(params, obs, detach=1.0):
            return obs
    else:
        d = cfg.d
        feature_net = networks.FeatureNet(d, cfg.hidden, k)
        aux_net = networks.AuxHeads(cfg.aux_hidden, env.obs_dim)
        learns = LEARNS[cfg.train]

        def init_features(k_phi, k_aux):
            return {"phi": feature_net.init(k_phi, jnp.zeros(env.obs_dim)), "aux": aux_net.init(k_aux, jnp.zeros(d))}

        def transition_features(params, batch):
            phi_all = feature_net.apply(params["phi"], batch.obs)
            return jnp.take_along_axis(phi_all, batch.action[:, None, None], axis=1)[:, 0]

        def sf_input(params, obs, detach=1.0):
            """phi(s, .) flattened. ``detach`` = 1 stops Psi's gradient at phi, 0 lets it flow into
            phi: the blend keeps both variants on one vmapped axis (same forward value)."""
            phi = feature_net.apply(params["phi"], obs)
            phi = detach * jax.lax.stop_gradient(phi) + (1.0 - detach) * phi
            return phi.reshape(*obs.shape[:-1], -1)

    w_rate = cfg.w_learning_rate or cfg.learning_rate
    transforms = {"train": optax.adam(cfg.learning_rate), "frozen": optax.set_to_zero()}
    if w_rate != cfg.learning_rate:
        transforms["train w"] = optax.adam(w_rate)

    def label(group):
        if group not in learns or (group == "w" and cfg.w_fit == "lstsq"):
            return "frozen"
        return "train w" if group == "w" and w_rate != cfg.learning_rate else "train"

    labels = lambda params: {g: jax.tree.map(lambda _: label(g), p) for g, p in params.items()}
    optimizer = optax.multi_transform(transforms, labels)
    return Agent(cfg=cfg, env=env, library=library, num_tasks=num_tasks, d=d, learns=frozenset(learns),
                 sf_net=networks.SFNet(num_skills, d, cfg.hidden, k), new_sf_net=networks.SFNet(num_tasks, d, cfg.hidden, k),
                 feature_net=feature_net, aux_net=aux_net, init_features=init_features,
                 transition_features=transition_features,
                 sf_input=sf_input, optimizer=optimizer, fits_w_by_lstsq=cfg.w_fit == "lstsq" and "w" in learns)
