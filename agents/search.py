"""Direct search over the *deterministic* SB3 policy (random search with common random numbers).

Why this stage exists (docs/agents.md, ``studies/exploration_noise.py``): PPO optimizes its
*stochastic* policy.  Under PPO's exploration noise (std 0.22) the S-turn's advantage over
a constant turn vanishes (paired d(MS) 0.054 +- 0.019 -> 0.003 +- 0.004 mrad^2 on 32
seeds), so the policy gradient does not favour the reversals and fine-tuning drifts away
from them, while the policy that is *evaluated* is the deterministic mean.  This stage
optimizes the deterministic mean itself.

Method: augmented random search (Mania, Guy & Recht 2018, "Simple random search provides
a competitive approach to reinforcement learning", V1 with top-b directions) on the
actor's parameters theta (``policy_net`` and ``action_net`` of an SB3 ``MlpPolicy``; the
value head and ``log_std`` are untouched), with common random numbers:

1. Draw ``directions`` Gaussian directions delta_k; every candidate theta +- sigma delta_k
   flies the *same* ``episodes`` env seeds of the iteration (fresh seeds every
   iteration, from ``seed``), so the difference r+ - r- of two candidates is the effect
   of the parameters alone, not of the random misalignment and sensor errors.
2. r is the mean episode return under the env's reward -- by default ``final_error``,
   ``-(e_T / 0.3 mrad)^2`` plus the envelope penalties -- so the search maximizes
   minus the mean square final misalignment and keeps to the envelope.
3. Keep the ``top`` directions with the largest max(r+, r-) and step
   ``theta += step / (top * sigma_r) * sum_k (r+_k - r-_k) delta_k``, sigma_r the
   standard deviation of the kept returns.
4. Every ``validate_every`` iterations the current theta flies the validation seeds
   (``validation_seed``...; disjoint from training, demonstration, tuning and evaluation
   seeds); the theta with the best validation return is the result.

Observations are normalized with the frozen ``VecNormalize`` statistics of the run, as
the saved model will see them.  The policy is evaluated in numpy (float64) inside worker
processes; the saved SB3 model is the same function in float32 (``tests/test_agents.py``
checks that both choose the same actions).

Batches: every (candidate, seed) pair of an iteration -- ``2 * directions * episodes``
of them -- is one slot of one vector-env batch, and so is every seed of a validation.
:class:`Evaluator` splits the batch into one sub-batch per worker
(:func:`fly_batch_task`: one vector env per worker process), and one agent step of a
sub-batch is one :meth:`Actor.batch` call, each slot with its own parameters.  A slot's
episode is the one :func:`_rollout` flies on the single env with the same parameters and
seed (``tests/test_vector_training.py``).

Config block (all keys optional)::

    search:
      iterations: 30
      directions: 8          # pairs of candidates per iteration
      top: 8                 # directions kept for the step (<= directions)
      episodes: 4            # env seeds per candidate per iteration
      sigma: 0.02            # exploration in parameter space
      step: 0.01             # step size
      workers: 2             # processes (local) or Ray CPUs (a local Ray instance)
      backend: local         # serial | local | ray (alignenv.execution); workers 1: serial
      ray_address: null      # backend ray: null starts a local instance; "auto" or
                             # "ray://host:10001" joins an existing cluster
      seed: 60000            # first training seed; iteration i uses seed + i * episodes
      validate_every: 5
      validation_episodes: 32
      validation_seed: 80000
      params: actor          # "actor": every layer of the actor; "head": action_net only
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import checked_fields
from alignenv.execution import BACKENDS, Backend, make_backend
from alignenv.progress import progress_bar

ROOT = Path(__file__).resolve().parent.parent

#: search key -> (type, check, allowed range as text)
_RANGES: dict[str, tuple[type | tuple[type, ...], Any, str]] = {
    "iterations": (int, lambda v: 0 <= v <= 10_000, "int in [0, 10000]"),
    "directions": (int, lambda v: 1 <= v <= 1_000, "int in [1, 1000]"),
    "top": (int, lambda v: 1 <= v <= 1_000, "int in [1, 1000] and <= directions"),
    "episodes": (int, lambda v: 1 <= v <= 1_000, "int in [1, 1000]"),
    "sigma": (float, lambda v: 0.0 < v <= 1.0, "float in (0, 1]"),
    "step": (float, lambda v: 0.0 < v <= 1.0, "float in (0, 1]"),
    "workers": (int, lambda v: 1 <= v <= 64, "int in [1, 64]"),
    "seed": (int, lambda v: 0 <= v < 2**31, "int in [0, 2**31)"),
    "validate_every": (int, lambda v: 1 <= v <= 10_000, "int in [1, 10000]"),
    "validation_episodes": (int, lambda v: 1 <= v <= 10_000, "int in [1, 10000]"),
    "validation_seed": (int, lambda v: 0 <= v < 2**31, "int in [0, 2**31)"),
    "params": (str, lambda v: v in ("actor", "head"), "'actor' or 'head'"),
    "backend": (str, lambda v: v in BACKENDS, " | ".join(BACKENDS)),
    "ray_address": ((str, type(None)), lambda v: v is None or bool(v.strip()),
                    "null (a local Ray instance), 'auto' or 'ray://host:port'"),
}

#: Seeds reserved elsewhere: evaluation (alignenv evaluate) starts here.
EVALUATION_SEED = 100_000


@dataclass(frozen=True)
class SearchConfig:
    """Validated ``search`` block of a training config (see the module docs)."""

    iterations: int = 30
    directions: int = 8
    top: int = 8
    episodes: int = 4
    sigma: float = 0.02
    step: float = 0.01
    workers: int = 2
    seed: int = 60_000
    validate_every: int = 5
    validation_episodes: int = 32
    validation_seed: int = 80_000
    params: str = "actor"
    backend: str = "local"
    ray_address: str | None = None

    @classmethod
    def from_dict(cls, d: Any) -> SearchConfig:
        if not isinstance(d, dict):
            raise ValueError(f"search must be a mapping; got {d!r}")
        unknown = set(d) - set(_RANGES)
        if unknown:
            raise ValueError(f"search: unknown key(s) {sorted(unknown)}; allowed: "
                             f"{sorted(_RANGES)}")
        kw = checked_fields("search", d, _RANGES)
        cfg = cls(**kw)
        if cfg.ray_address is not None and cfg.backend != "ray":
            raise ValueError(f"search.ray_address={cfg.ray_address!r}; allowed: only with "
                             f"search.backend 'ray' (got {cfg.backend!r})")
        if cfg.top > cfg.directions:
            raise ValueError(f"search.top={cfg.top!r}; allowed: <= search.directions "
                             f"({cfg.directions})")
        train_end = cfg.seed + cfg.iterations * cfg.episodes
        val = (cfg.validation_seed, cfg.validation_seed + cfg.validation_episodes)
        if train_end > val[0] and cfg.seed < val[1]:
            raise ValueError(f"search: training seeds {cfg.seed}..{train_end - 1} overlap the "
                             f"validation seeds {val[0]}..{val[1] - 1}; allowed: disjoint ranges")
        if max(train_end, val[1]) > EVALUATION_SEED:
            raise ValueError(f"search: seeds reach {max(train_end, val[1]) - 1}; allowed: below "
                             f"the evaluation seeds ({EVALUATION_SEED}..)")
        return cfg


# -- the actor as a numpy function ---------------------------------------------------------

@dataclass
class Actor:
    """The deterministic action of an SB3 ``MlpPolicy``: normalize, tanh MLP, linear, clip."""

    shapes: list[tuple[tuple[int, int], tuple[int]]]  # (W, b) shapes, input to output
    obs_mean: np.ndarray | None
    obs_var: np.ndarray | None
    clip_obs: float
    epsilon: float
    low: np.ndarray
    high: np.ndarray

    @property
    def size(self) -> int:
        return sum(w[0] * w[1] + b[0] for w, b in self.shapes)

    def layers(self, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(W, b)`` per layer of *theta* (P,), or their stacks ``(N, o, i)``, ``(N, o)``
        of a stack of parameter vectors (N, P)."""
        lead = theta.shape[:-1]
        out, i = [], 0
        for (wo, wi), (bo,) in self.shapes:
            w = theta[..., i:i + wo * wi].reshape(*lead, wo, wi)
            i += wo * wi
            out.append((w, theta[..., i:i + bo]))
            i += bo
        return out

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``VecNormalize.normalize_obs`` with the frozen statistics (float64)."""
        x = np.asarray(obs, dtype=np.float64)
        if self.obs_mean is None or self.obs_var is None:
            return x
        return np.clip((x - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon),
                       -self.clip_obs, self.clip_obs)

    def batch(self, thetas: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The actions (N, act_dim) of N parameter vectors *thetas* (N, P) on N
        observations *obs* (N, obs_dim), row by row: ``x <- tanh(W_n x_n + b_n)`` for the
        hidden layers, ``clip(W_n x_n + b_n)`` for the last, one batched product per
        layer over the N weight stacks."""
        x = self.normalize(obs)
        layers = self.layers(np.asarray(thetas, dtype=np.float64))
        for w, b in layers[:-1]:
            x = np.tanh(np.einsum("noi,ni->no", w, x) + b)
        w, b = layers[-1]
        return np.clip(np.einsum("noi,ni->no", w, x) + b, self.low, self.high)

    def __call__(self, theta: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """The action of one parameter vector on one observation (:meth:`batch`, N = 1)."""
        return self.batch(np.asarray(theta)[None], np.asarray(obs)[None])[0]


def actor_of(model: Any, venv: Any) -> tuple[Actor, np.ndarray]:
    """The numpy :class:`Actor` of ``model.policy`` and its flat parameters."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    policy = model.policy
    if policy.activation_fn is not torch.nn.Tanh:
        raise ValueError("search: the policy's activation_fn must be Tanh (MlpPolicy default)")
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    shapes, flat = [], []
    for lin in linears:
        w = lin.weight.detach().cpu().numpy().astype(np.float64)
        b = lin.bias.detach().cpu().numpy().astype(np.float64)
        shapes.append((w.shape, b.shape))
        flat += [w.ravel(), b]
    mean = var = None
    clip_obs, eps = 10.0, 1e-8
    if isinstance(venv, VecNormalize) and venv.norm_obs:
        rms = venv.obs_rms
        if isinstance(rms, dict):
            raise ValueError("search: dict observations are not supported (Box only)")
        mean = np.asarray(rms.mean, dtype=np.float64).copy()
        var = np.asarray(rms.var, dtype=np.float64).copy()
        clip_obs, eps = float(venv.clip_obs), float(venv.epsilon)
    space = policy.action_space
    actor = Actor(shapes, mean, var, clip_obs, eps,
                  np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64))
    return actor, np.concatenate(flat)


def load_into(model: Any, actor: Actor, theta: np.ndarray) -> None:
    """Write *theta* into ``model.policy`` (the inverse of :func:`actor_of`)."""
    import torch

    policy = model.policy
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    with torch.no_grad():
        for lin, (w, b) in zip(linears, actor.layers(theta), strict=True):
            lin.weight.copy_(torch.as_tensor(w, dtype=lin.weight.dtype))
            lin.bias.copy_(torch.as_tensor(b, dtype=lin.bias.dtype))


# -- rollouts on the execution backend -----------------------------------------------------

@dataclass(frozen=True)
class WorkerSpec:
    """What a worker needs besides the parameters: the env to build and the actor."""

    env_id: str
    env_kwargs: dict[str, Any]
    actor: Actor

    def env_key(self) -> str:
        return json.dumps([self.env_id, self.env_kwargs], sort_keys=True, default=repr)


#: (parameters or None, seeds, baseline or None): one candidate on a few seeds
Chunk = tuple[np.ndarray | None, list[int], str | None]
Result = tuple[float, float, bool]  # (return, final misalignment [rad], terminated)
#: One backend task: the candidates ``(theta or None, baseline or None)`` and the slots
#: ``(candidate index, seed)`` of one vector-env batch.
Batch = tuple[list[tuple[np.ndarray | None, str | None]], list[tuple[int, int]]]

#: per-process cache of the workers (every backend): (env key, slots) -> vector env
_VENVS: dict[tuple[str, int], Any] = {}


def _vector_env(spec: WorkerSpec, n: int) -> Any:
    """This process's vector env of *n* slots for *spec* (built on first use)."""
    from alignenv.evaluation.episodes import make_vector_env

    key = (spec.env_key(), int(n))
    if key not in _VENVS:
        _VENVS[key] = make_vector_env(spec.env_id, n, spec.env_kwargs)
    return _VENVS[key]


def _rollout(env: Any, actor: Actor, theta: np.ndarray | None, seed: int,
             baseline: str | None = None) -> Result:
    """(return, final misalignment [rad], terminated) of one episode on *seed* on the
    single env *env*: the reference the batched :func:`fly_batch_task` is tested against."""
    policy = None
    if baseline is not None:
        from alignenv.baselines import make_baseline

        policy = make_baseline(baseline, env=env)
    obs, _ = env.reset(seed=seed)
    total, done, term, info = 0.0, False, False, {}
    while not done:
        a = (policy.predict(obs)[0] if policy is not None else actor(theta, obs))
        obs, r, term, trunc, info = env.step(np.asarray(a, dtype=np.float32))
        total += float(r)
        done = term or trunc
    return total, float(info.get("misalignment", math.nan)), bool(term)


def batch_actor(venv: Any, actor: Actor, cands: Sequence[tuple[np.ndarray | None, str | None]],
                owner: Sequence[int]) -> Any:
    """``act(obs (N, obs_dim)) -> (N, act_dim)`` for a batch whose slot ``i`` flies
    candidate ``cands[owner[i]]``: the parameter candidates' slots in one
    :meth:`Actor.batch` call (each slot with its own parameters), each baseline's slots
    in one call of its (batched) ``predict``."""
    from alignenv.baselines import make_baseline
    from alignenv.evaluation.episodes import settings_env

    owner_a = np.asarray(owner)
    is_theta = np.array([cands[k][0] is not None for k in owner], dtype=bool)
    learned = np.flatnonzero(is_theta)
    stack = (np.stack([cands[owner[i]][0] for i in learned]) if learned.size else None)
    scripted: list[tuple[np.ndarray, Any]] = []
    for name in sorted({c[1] for c in cands if c[0] is None and c[1] is not None}):
        idx = np.flatnonzero(~is_theta & np.isin(owner_a, [k for k, c in enumerate(cands)
                                                           if c[0] is None and c[1] == name]))
        if idx.size:
            scripted.append((idx, make_baseline(name, env=settings_env(venv))))
    n_act = int(np.prod(venv.single_action_space.shape))

    def act(obs: np.ndarray) -> np.ndarray:
        a = np.zeros((len(obs), n_act), dtype=np.float32)
        if stack is not None:
            a[learned] = actor.batch(stack, obs[learned])
        for idx, policy in scripted:
            a[idx] = policy.predict(obs[idx])[0]
        return a

    return act


def fly_batch_task(task: tuple[WorkerSpec, Batch]) -> list[Result]:
    """One backend task: a batch of (candidate, seed) slots flown as one vector-env batch
    in a worker (:func:`alignenv.evaluation.episodes.fly_batch`); results in slot order."""
    from alignenv.evaluation.episodes import fly_batch

    spec, (cands, slots) = task
    venv = _vector_env(spec, len(slots))
    act = batch_actor(venv, spec.actor, cands, [k for k, _ in slots])
    eps = fly_batch(venv, act, [s for _, s in slots])
    return [(e.episode_return, float(e.final_info.get("misalignment", math.nan)), e.terminated)
            for e in eps]


def chunk_size(episodes: int, workers: int) -> int:
    """Slots per task so that *episodes* episodes make at least *workers* tasks."""
    return max(1, -(-episodes // workers))


def search_backend(backend: str = "local", workers: int = 2,
                   address: str | None = None) -> Backend:
    """The backend of the search: *backend* (``local`` with one worker: ``serial``).

    A Ray instance started here gets this checkout on ``PYTHONPATH``, so its workers
    import ``agents.search``; nodes of an existing cluster need it there themselves
    (``ray job submit --working-dir .``, docs/agents.md).
    """
    if backend == "local" and workers == 1:
        backend = "serial"
    if backend == "ray" and address is None:
        import os

        parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        if str(ROOT) not in parts:
            os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *parts])
    return make_backend(backend, workers, address)


class Evaluator:
    """Flies candidate parameter vectors on given seeds on an execution backend.

    Every (candidate, seed) pair of a :meth:`run` is one slot of one batch; the slots are
    split into one vector-env batch per worker (:func:`chunk_size`), and the results come
    back in the order of the candidates and seeds whatever the backend and worker count.
    *backend* (an open :class:`~alignenv.execution.Backend`) is used and left open;
    otherwise one is made from *backend_name*, *workers*, *address* and closed by
    :meth:`close`.
    """

    def __init__(self, env_id: str, env_kwargs: dict[str, Any], actor: Actor, workers: int = 1,
                 backend_name: str = "local", address: str | None = None,
                 backend: Backend | None = None):
        self.spec = WorkerSpec(env_id, dict(env_kwargs), actor)
        self._own = backend is None
        self.backend = backend if backend is not None else search_backend(backend_name,
                                                                          workers, address)
        self.workers = self.backend.workers

    def run(self, candidates: Sequence[Chunk]) -> list[list[Result]]:
        """Per candidate ``(theta, seeds, baseline)``: its results on its seeds, in order."""
        cands = [(theta, baseline) for theta, _, baseline in candidates]
        slots = [(k, int(s)) for k, (_, seeds, _) in enumerate(candidates) for s in seeds]
        size = chunk_size(len(slots), self.workers)
        tasks = [(self.spec, (cands, slots[i:i + size])) for i in range(0, len(slots), size)]
        out: list[list[Result]] = [[] for _ in candidates]
        flat = [r for res in self.backend.map(fly_batch_task, tasks) for r in res]
        for (k, _), r in zip(slots, flat, strict=True):
            out[k].append(r)
        return out

    def close(self) -> None:
        if self._own:
            self.backend.close()


def searched_slice(actor: Actor, params: str) -> slice:
    """The part of the flat parameter vector the search perturbs: all of it
    (``"actor"``) or the last layer, ``action_net`` (``"head"``)."""
    if params == "actor":
        return slice(0, actor.size)
    (wo, wi), (bo,) = actor.shapes[-1]
    return slice(actor.size - wo * wi - bo, actor.size)


def ars_step(theta: np.ndarray, deltas: np.ndarray, r_plus: np.ndarray, r_minus: np.ndarray,
             step: float, top: int) -> tuple[np.ndarray, float]:
    """One update of augmented random search (V1-t; step 3 of the module docs).

    *deltas* (k, n) are the directions, *r_plus*/*r_minus* (k,) the mean returns of
    ``theta +- sigma delta``.  Keeps the *top* directions with the largest
    ``max(r+, r-)`` and returns the new theta and the standard deviation of the kept
    returns (theta unchanged if they are all equal).
    """
    r_plus, r_minus = np.asarray(r_plus, dtype=float), np.asarray(r_minus, dtype=float)
    keep = np.argsort(-np.maximum(r_plus, r_minus), kind="stable")[:top]
    sigma_r = float(np.std(np.concatenate([r_plus[keep], r_minus[keep]])))
    if sigma_r == 0.0:
        return theta, 0.0
    diff = r_plus[keep] - r_minus[keep]
    return theta + step / (len(keep) * sigma_r) * (diff @ deltas[keep]), sigma_r


def _summary(res: Sequence[Result]) -> dict[str, float]:
    r = np.array([x[0] for x in res])
    e = np.array([x[1] for x in res])
    return {"mean_return": float(r.mean()), "rms_final_misalignment": float(np.sqrt(np.mean(e**2))),
            "terminated": int(sum(x[2] for x in res))}


def ars_iteration(ev: Evaluator, theta: np.ndarray, it: int, rng: np.random.Generator,
                  free: slice, cfg: SearchConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """Iteration *it* (from 1) of the search: steps 1-3 of the module docs.

    Draws the directions from *rng*, flies every candidate on the iteration's seeds
    through *ev* (all of them in one round of backend tasks) and returns the new theta
    and the iteration's log entry.
    """
    seeds = [cfg.seed + (it - 1) * cfg.episodes + j for j in range(cfg.episodes)]
    deltas = np.zeros((cfg.directions, theta.size))
    deltas[:, free] = rng.standard_normal((cfg.directions, int(free.stop - free.start)))
    res = ev.run([(theta + sign * cfg.sigma * d, seeds, None)
                  for d in deltas for sign in (1.0, -1.0)])
    r = np.array([[x[0] for x in c] for c in res]).reshape(cfg.directions, 2,
                                                            cfg.episodes).mean(-1)
    theta, sigma_r = ars_step(theta, deltas, r[:, 0], r[:, 1], cfg.step, cfg.top)
    return theta, {"iteration": it, "train_mean_return": float(r.mean()),
                   "train_spread": sigma_r, "seeds": [seeds[0], seeds[-1]]}


def search(model: Any, venv: Any, env_id: str, env_kwargs: dict[str, Any], cfg: SearchConfig,
           log_path: Path | None = None, progress: bool = True,
           compare_baseline: str | None = None, tb_dir: Path | None = None,
           backend: Backend | None = None) -> dict[str, Any]:
    """Run the search on ``model.policy`` (updated in place to the selected parameters).

    Returns what ``run.json["search"]`` records: the configuration, the validation
    history and the selected iteration.  With *compare_baseline* the baseline flies the
    validation seeds once, for the log.  *log_path* receives one JSON line per iteration
    and validation; *tb_dir* TensorBoard scalars (``search/*``, step = iteration).
    The episodes run on *backend* (left open) or on one made from ``cfg.backend``,
    ``cfg.workers`` and ``cfg.ray_address``; the results do not depend on which.
    """
    actor, theta = actor_of(model, venv)
    free = searched_slice(actor, cfg.params)
    rng = np.random.default_rng(cfg.seed)
    ev = Evaluator(env_id, env_kwargs, actor, cfg.workers, cfg.backend, cfg.ray_address,
                   backend=backend)
    val_seeds = list(range(cfg.validation_seed, cfg.validation_seed + cfg.validation_episodes))
    history: list[dict[str, Any]] = []
    t0 = time.time()
    writer = None
    if tb_dir is not None:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(Path(tb_dir) / "search"))

    def log(entry: dict[str, Any]) -> None:
        history.append(entry)
        if log_path is not None:
            with open(log_path, "a") as fh:
                fh.write(json.dumps(entry) + "\n")
        it = entry["iteration"]
        if writer is None or it is None:
            return
        if "validation" in entry:
            v = entry["validation"]
            writer.add_scalar("search/validation_rms_final_misalignment_mrad",
                              1e3 * v["rms_final_misalignment"], it)
            writer.add_scalar("search/validation_mean_return", v["mean_return"], it)
        else:
            writer.add_scalar("search/train_mean_return", entry["train_mean_return"], it)

    def validate(it: int, th: np.ndarray) -> dict[str, Any]:
        summary = _summary(ev.run([(th, val_seeds, None)])[0])
        log({"iteration": it, "validation": summary, "wall_time_s": round(time.time() - t0, 1)})
        return summary

    try:
        base = None
        if compare_baseline is not None:
            base = _summary(ev.run([(None, val_seeds, compare_baseline)])[0])
            log({"iteration": None, "baseline": compare_baseline, "validation": base})
        best = validate(0, theta)
        best_theta, best_it = theta.copy(), 0
        it_range: Any = range(1, cfg.iterations + 1)
        bar = None
        if progress:
            bar = progress_bar(it_range, desc="policy search", unit="iter", leave=True)
            it_range = bar
        for it in it_range:
            theta, entry = ars_iteration(ev, theta, it, rng, free, cfg)
            log(entry)
            if it % cfg.validate_every == 0 or it == cfg.iterations:
                s = validate(it, theta)
                if s["mean_return"] > best["mean_return"]:
                    best, best_theta, best_it = s, theta.copy(), it
                if bar is not None:
                    bar.set_postfix(val_rms_mrad=f"{1e3 * s['rms_final_misalignment']:.3f}",
                                    best_it=best_it)
    finally:
        ev.close()
        if writer is not None:
            writer.close()
    load_into(model, actor, best_theta)
    return {"config": asdict(cfg), "parameters": int(free.stop - free.start),
            "baseline_validation": base, "selected_iteration": best_it,
            "selected_validation": best,
            "validation": [h for h in history if "validation" in h and h["iteration"] is not None],
            "wall_time_s": round(time.time() - t0, 1)}


def plot_history(jsonl: Path, path: Path) -> Path:
    """Plot a run's ``search.jsonl``: validation RMS per iteration, the baseline's level,
    and the training candidates' mean return (PNG at *path*)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in Path(jsonl).read_text().splitlines() if line.strip()]
    val = [(r["iteration"], 1e3 * r["validation"]["rms_final_misalignment"])
           for r in rows if "validation" in r and r["iteration"] is not None]
    base = [r for r in rows if r.get("baseline")]
    train = [(r["iteration"], r["train_mean_return"]) for r in rows if "train_mean_return" in r]
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax.plot(*zip(*val, strict=True), "o-", label="policy (validation seeds)")
    if base:
        ax.axhline(1e3 * base[0]["validation"]["rms_final_misalignment"], color="k", ls="--",
                   label=f"{base[0]['baseline']} (same seeds)")
    ax.set_ylabel("RMS final misalignment [mrad]")
    ax.legend()
    ax.grid(alpha=0.3)
    if train:
        bx.plot(*zip(*train, strict=True), ".", color="gray")
    bx.set_xlabel("search iteration")
    bx.set_ylabel("mean return of the\ncandidates (training seeds)")
    bx.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
