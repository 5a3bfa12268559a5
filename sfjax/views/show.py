"""Watch the skills move: greedy episodes of stored agents drawn as an animated GIF.

``greedy_episodes`` runs one greedy episode per task of one agent and seed and keeps, per step,
the state, the task's reward, the prediction phi^T w and the skill GPI acted by;
``draw`` animates any number of them as panels (one per agent and task) with matplotlib, so it
needs no OpenGL. ``python -m sfjax.run show`` is the command line of ``show``; ``draw_final``
draws the episodes a run's final evaluation traced (``sfjax.loop.phase.Trace``), with no rollout of its own.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402
from PIL import Image  # noqa: E402

from sfjax import tasks as tasks_lib  # noqa: E402
from sfjax.config import paper_first  # noqa: E402
from sfjax.envs.base import Env  # noqa: E402
from sfjax.learning.agent import Agent, make_agent, skill_mask  # noqa: E402
from sfjax.loop import rollout, seeding  # noqa: E402
from sfjax.loop.compile_time import RUN_ONCE  # noqa: E402
from sfjax.storage import files  # noqa: E402
from sfjax.storage.stored import Library, TransferAgents  # noqa: E402

MAX_PANELS = 20  # every agent of a library (4 x 5 tasks); pick agents or tasks beyond it
FPS = 20
DPI = 90


@dataclasses.dataclass
class Episode:
    """One greedy episode of one agent on one task."""

    title: str
    task: tasks_lib.Task  # the task's own (unstacked) fields, for drawing its goals
    obs: np.ndarray  # (T + 1, obs_dim): the states, the first one the reset
    reward: np.ndarray  # (T,)
    predicted: np.ndarray  # (T,): phi(s, a, s')^T w, the agent's own reward prediction
    skill: np.ndarray | None  # (T,): the skill GPI acted by (index; >= num_skills: a new one), or None


@functools.partial(jax.jit, static_argnums=0, compiler_options=RUN_ONCE)
def greedy_episodes(agent: Agent, params: dict, skill_mask: jax.Array, family: tasks_lib.Task, key: jax.Array):
    """One greedy episode for each task of ``family`` (params of one seed; params["w"] one row a
    task): obs (tasks, T + 1, obs_dim), reward, predicted and skill (tasks, T)."""
    env = agent.env

    def one(task, key):
        policy = agent.policy(params, skill_mask, task, 0.0)
        obs, actions, next_obs = rollout.rollout(env, key, policy, env.episode_length)
        reward = jax.vmap(lambda o: tasks_lib.reward(jax.tree.map(lambda x: x[task], family), o, env))(next_obs)
        return (jnp.concatenate([obs, next_obs[-1:]]), reward, *agent.annotate(params, skill_mask, task, obs, actions, next_obs))

    n = tasks_lib.num_tasks(family)
    return jax.vmap(one)(jnp.arange(n), jax.random.split(key, n))


def episodes_of(agent: Agent, params: dict, skill_mask: jax.Array, family: tasks_lib.Task, names: list[str],
                key: jax.Array, prefix: str = "") -> list[Episode]:
    """Episode records, titled ``prefix + task name``; no skill labels where each task may use
    only one skill."""
    return _episodes(prefix, names, family, *map(np.asarray, greedy_episodes(agent, params, skill_mask, family, key)))


def _episodes(prefix: str, names: list[str], family: tasks_lib.Task, obs, reward, predicted, skill) -> list[Episode]:
    """Episode records of tasks (leading axis of the arrays), titled ``prefix + task name``; no
    skill labels where each task may use only one skill (labels -1)."""
    skill = None if np.all(skill < 0) else skill
    return [Episode(f"{prefix}{name}", jax.tree.map(lambda x: np.asarray(x[i]), family), obs[i], reward[i],
                    predicted[i], None if skill is None else skill[i]) for i, name in enumerate(names)]


def draw_final(traces: dict, family: tasks_lib.Task, names: list[str], num_skills: int, path: pathlib.Path, env: Env):
    """A run's final greedy policy as a GIF, from the episodes its last evaluation traced (seed 0
    of each agent, ``sfjax.loop.driver.Trained.traces``): as many agents (rows) as fit MAX_PANELS, each on
    its first tasks. Returns draw's summary, or None where the run traced none (say, a resumed run
    that had nothing left to train)."""
    if not traces:
        return None
    tasks = min(len(names), MAX_PANELS)
    episodes = []
    shown = sorted(traces.items(), key=lambda item: paper_first(item[0].name))[: max(1, MAX_PANELS // tasks)]
    for agent, trace in shown:
        obs, reward, predicted, skill = (np.asarray(x)[:tasks] for x in trace)
        episodes += _episodes(f"{agent.name}: ", names[:tasks], family, obs, reward, predicted, skill)
    return draw(episodes, env, path, num_skills, columns=tasks)


def _arm(env, obs: np.ndarray) -> np.ndarray:
    """The arm's three points (base, elbow, fingertip) at each state: (..., 3, 2)."""
    l1 = env.link_lengths[0]
    elbow = np.stack([l1 * np.cos(obs[..., 0]), l1 * np.sin(obs[..., 0])], -1)
    tip = np.asarray(env.fingertip(jnp.asarray(obs)))
    return np.stack([np.zeros_like(elbow), elbow, tip], -2)


def _label(skill: int, num_skills: int) -> str:
    return f"skill {skill}" if skill < num_skills else "new skill"


def draw(episodes: list[Episode], env, path: pathlib.Path, num_skills: int, columns: int | None = None,
         fps: int = FPS) -> dict:
    """Animate the episodes side by side, one frame per step; writes a GIF (Pillow) at ``path``
    and, where ffmpeg is on the PATH, an MP4 beside it. Returns {"frames", "panels", "size"}."""
    if not episodes or len(episodes) > MAX_PANELS:
        raise ValueError(f"a GIF holds 1 to {MAX_PANELS} panels, got {len(episodes)}: pick agents or tasks")
    columns = columns or min(len(episodes), 4)
    rows = -(-len(episodes) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(2.6 * columns, 2.9 * rows), squeeze=False)
    reach = sum(env.link_lengths) * 1.15
    arms = [_arm(env, e.obs) for e in episodes]
    artists = []
    for ax, e in zip(axes.flat, episodes):
        ax.set(xlim=(-reach, reach), ylim=(-reach, reach), aspect="equal", xticks=[], yticks=[])
        ax.set_title(e.title, fontsize=8)
        for g, weight in zip(np.asarray(e.task.goal), np.asarray(e.task.goal_weight)):
            if weight > 0:
                ax.plot(*g, marker="*", color="tab:orange", markersize=6 + 6 * weight / np.max(e.task.goal_weight))
        if np.any(np.asarray(e.task.speed)):
            ax.text(0.03, 0.9, "speed ({:g}, {:g})".format(*np.asarray(e.task.speed)), transform=ax.transAxes, fontsize=6)
        trail, = ax.plot([], [], color="tab:blue", alpha=0.4, linewidth=0.8)
        arm, = ax.plot([], [], color="black", marker="o", markersize=3, linewidth=2)
        text = ax.text(0.03, 0.03, "", transform=ax.transAxes, fontsize=6, family="monospace")
        artists.append((trail, arm, text))
    for ax in list(axes.flat)[len(episodes):]:
        ax.axis("off")
    fig.tight_layout()
    frames = len(episodes[0].reward)

    def update(t):
        for (trail, arm, text), e, points in zip(artists, episodes, arms):
            trail.set_data(points[: t + 2, 2, 0], points[: t + 2, 2, 1])
            arm.set_data(points[t + 1, :, 0], points[t + 1, :, 1])
            label = "" if e.skill is None else f"  {_label(int(e.skill[t]), num_skills)}"
            text.set_text(f"t {t + 1:3d}  r {e.reward[t]:+.2f}  phi'w {e.predicted[t]:+.2f}{label}")
        return [a for group in artists for a in group]

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.set_dpi(DPI)
    # the axes, goals and titles drawn once; each frame redraws only the arm, trail and text
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    images = []
    for t in range(frames):
        canvas.restore_region(background)
        for artist in update(t):
            artist.axes.draw_artist(artist)
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    with files.replaced(path) as tmp:
        images[0].save(tmp, save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)
    if animation.writers.is_available("ffmpeg"):
        with files.replaced(path.with_suffix(".mp4")) as tmp:
            animation.FuncAnimation(fig, update, frames=frames).save(tmp, writer=animation.FFMpegWriter(fps=fps), dpi=DPI)
    plt.close(fig)
    return {"frames": frames, "panels": len(episodes), "size": images[0].size}


def show(stored: Library | TransferAgents, out: pathlib.Path, agents: list[str] | None = None, seed: int = 0,
         tasks: list[int] | None = None, task_names: list[str] | None = None) -> dict:
    """Greedy episodes of ``agents`` (default: every stored agent) of ``seed`` as a GIF at ``out``,
    a row of panels per agent and a panel per task. A library's agents act on its own tasks, each
    task by its own skill; a transfer's (``sfjax.phases.transfer.load_transferred``) on the transfer's
    tasks by GPI over its library's skills, with its w'. ``tasks``: indices of the tasks to draw
    (default: all). Raises ValueError naming bad input."""
    transfer = isinstance(stored, TransferAgents)
    library = stored.library if transfer else stored
    agents = agents or stored.agents
    unknown = [a for a in agents if a not in stored.params]
    if unknown:
        raise ValueError(f"unknown agent {', '.join(unknown)}; {stored.path or 'the library'} holds {', '.join(stored.agents)}")
    if not 0 <= seed < stored.seeds:
        raise ValueError(f"seed {seed} out of range: the run holds seeds 0 to {stored.seeds - 1}")
    n = tasks_lib.num_tasks(stored.tasks)
    tasks = list(range(n)) if tasks is None else tasks
    if any(not 0 <= i < n for i in tasks):
        raise ValueError(f"task indices must lie in [0, {n - 1}], got {tasks}")
    names = task_names or (stored.task_names if transfer else [f"{stored.family}{i}" for i in range(n)])
    if len(agents) * len(tasks) > MAX_PANELS:
        raise ValueError(f"{len(agents)} agents x {len(tasks)} tasks make more than {MAX_PANELS} panels: "
                         "pick agents or tasks")
    pick = lambda x: x[np.asarray(tasks)]
    episodes = []
    for i, name in enumerate(agents):
        agent = make_agent(stored.configs[name], library.env, library.tasks, n)
        mask = skill_mask(agent, "gpi" if transfer else "own")
        params = jax.tree.map(lambda x: x[seed], stored.params[name])
        params = {**params, "w": pick(params["w"])}
        key = jax.random.fold_in(seeding.seed_keys(seeding.SHOW, stored.first_seed + seed, 1)[0], i)
        episodes += episodes_of(agent, params, pick(mask), jax.tree.map(pick, stored.tasks),
                                [names[t] for t in tasks], key, prefix=f"{name}: ")
    return draw(episodes, library.env, out, tasks_lib.num_tasks(library.tasks), columns=len(tasks))
