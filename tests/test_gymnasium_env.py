"""lakejax/FrozenLake-v1 through gymnasium's API against gymnasium's own FrozenLake-v1."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
import scipy.stats
from gymnasium.envs.toy_text import frozen_lake as gym_frozen_lake
from gymnasium.utils.env_checker import check_env

import lakejax
from lakejax import gymnasium_adapter

SIGNIFICANCE = 1e-4  # chi-square tests fail below this p-value
MULTI_START = ["SFFS", "FHFH", "SFFH", "HFFG"]


def chi_square(counts, probs, min_count=20):
  """Pooled chi-square of next-state counts `[S, A, S']` against a model `[S, A, S']`.

  Sums the Pearson statistics of every `(s, a)` seen at least `min_count` times (so that each
  outcome's expected count is at least 6 at gymnasium's 1/3 slip rate) and their degrees of
  freedom. Returns `(p_value, dof)`; an observed outcome the model gives probability 0 has
  p-value 0.
  """
  stat = dof = 0.0
  for s, a in zip(*np.nonzero(counts.sum(-1) >= min_count)):
    observed, n = counts[s, a], counts[s, a].sum()
    support = probs[s, a] > 0
    if np.any(observed[~support]):
      return 0.0, dof
    expected = n * probs[s, a][support]
    stat += ((observed[support] - expected) ** 2 / expected).sum()
    dof += support.sum() - 1
  return (float(scipy.stats.chi2.sf(stat, dof)) if dof else 1.0), dof


def sample_transitions(env, num_steps, seed=0):
  """Random-action counts `[S, A, S']` with the `info["prob"]` of each step, and resets."""
  rng = np.random.default_rng(seed)
  n, _ = env.observation_space.n, env.action_space.n
  counts = np.zeros((n, 4, n), np.int64)
  probs_seen = []
  obs, _ = env.reset(seed=seed)
  for _ in range(num_steps):
    action = int(rng.integers(4))
    next_obs, _, terminated, truncated, info = env.step(action)
    counts[obs, action, next_obs] += 1
    probs_seen.append((obs, action, next_obs, info["prob"]))
    obs = env.reset()[0] if terminated or truncated else next_obs
  return counts, probs_seen


@pytest.mark.parametrize("env_id,kwargs", [
    ("FrozenLake-v1", {}),
    ("FrozenLake8x8-v1", {}),
    ("FrozenLake-v1", {"desc": gym_frozen_lake.generate_random_map(size=5, p=0.8, seed=3),
                       "success_rate": 0.6}),
])
def test_step_frequencies_equal_gymnasium_model(gym_ref, env_id, kwargs):
  env = gym.make("lakejax/" + env_id, **kwargs)
  model = gym_ref.model_of(gym.make(env_id, **kwargs))
  np.testing.assert_allclose(lakejax.transitions(env.unwrapped.lake).probs, model.probs,
                             atol=1e-6)
  counts, probs_seen = sample_transitions(env, 5000)
  p_value, dof = chi_square(counts, model.probs)
  assert dof >= 20 and p_value > SIGNIFICANCE, (p_value, dof)
  # A model with a wrong slip (opposite instead of one perpendicular: action a moves like
  # gymnasium's a + 1) is rejected by the same test on the same samples.
  wrong = np.roll(model.probs, -1, axis=1)
  assert chi_square(counts, wrong)[0] < SIGNIFICANCE
  # info["prob"] is the probability gymnasium lists for one outcome of P[s][a] landing there.
  unwrapped = gym.make(env_id, **kwargs).unwrapped
  for s, a, s_next, prob in probs_seen[:500]:
    assert any(abs(p - prob) < 1e-12 and t == s_next for p, t, _, _ in unwrapped.P[s][a]), (
        s, a, s_next, prob)


def test_reset_distribution_uniform_over_start_tiles(gym_ref):
  env = gym.make("lakejax/FrozenLake-v1", desc=MULTI_START)
  start = gym_ref.model_of(gym.make("FrozenLake-v1", desc=MULTI_START)).start
  env.reset(seed=0)
  counts = np.bincount([env.reset()[0] for _ in range(2000)], minlength=16)
  assert np.all(counts[start == 0] == 0)
  assert scipy.stats.chisquare(counts[start > 0]).pvalue > SIGNIFICANCE
  # The same test rejects a start distribution that favours one S tile 2:1.
  wrong = np.where(start > 0, 1.0, 0.0)
  wrong[np.argmax(start)] = 2.0
  wrong = wrong[start > 0] / wrong.sum() * counts.sum()
  assert scipy.stats.chisquare(counts[start > 0], wrong).pvalue < SIGNIFICANCE


def _warnings_of(fn):
  with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    fn()
  return sorted({f"{w.category.__name__}: {w.message}" for w in caught})


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "FrozenLake8x8-v1"])
def test_check_env_no_warnings_beyond_gymnasium(env_id):
  def run(full_id, **kwargs):
    def fn():
      env = gym.make(full_id, **kwargs)
      # gymnasium's FrozenLake needs pygame for its render check; skip it for both.
      check_env(env.unwrapped, skip_render_check=True)
      obs, _ = env.reset(seed=0)  # the passive checker on the wrapped env
      for _ in range(30):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
          env.reset()
    return _warnings_of(fn)

  assert run("lakejax/" + env_id) == run(env_id) == []
  # And with the render check, which gymnasium's FrozenLake cannot run without pygame.
  assert _warnings_of(lambda: check_env(gym.make("lakejax/" + env_id).unwrapped)) == []


def test_spaces_types_and_info_match_gymnasium():
  env, ref = gym.make("lakejax/FrozenLake8x8-v1"), gym.make("FrozenLake8x8-v1")
  assert env.observation_space == ref.observation_space == gym.spaces.Discrete(64)
  assert env.action_space == ref.action_space == gym.spaces.Discrete(4)
  (obs, info), (ref_obs, ref_info) = env.reset(seed=1), ref.reset(seed=1)
  assert type(obs) is type(ref_obs) is int and info == ref_info == {"prob": 1}
  out, ref_out = env.step(2), ref.step(2)
  assert [type(x) for x in out] == [type(x) for x in ref_out]
  assert out[4].keys() == ref_out[4].keys() == {"prob"}
  assert env.spec.max_episode_steps == ref.spec.max_episode_steps == 200
  assert env.spec.reward_threshold == ref.spec.reward_threshold


def test_reset_seed_reproducible():
  def trajectory(seed):
    env = gym.make("lakejax/FrozenLake8x8-v1")
    out = [env.reset(seed=seed)[0]]
    for t in range(60):
      obs, reward, terminated, truncated, info = env.step(t % 4)
      out.append((obs, reward, terminated, truncated, info["prob"]))
      if terminated or truncated:
        out.append(env.reset()[0])
    return out

  assert trajectory(7) == trajectory(7)
  assert trajectory(7) != trajectory(8)
  # Reseeding mid-run restarts the same stream.
  env = gym.make("lakejax/FrozenLake-v1")
  first = [env.reset(seed=3)] + [env.step(1)[:4] for _ in range(5)]
  again = [env.reset(seed=3)] + [env.step(1)[:4] for _ in range(5)]
  assert first == again


def test_ansi_render_equals_gymnasium():
  env = gym.make("lakejax/FrozenLake-v1", render_mode="ansi")
  ref = gym.make("FrozenLake-v1", render_mode="ansi").unwrapped
  ref.reset(seed=0)
  env.reset(seed=0)
  for t in range(40):
    ref.s, ref.lastaction = env.unwrapped.s, env.unwrapped.lastaction
    assert env.render() == ref.render()
    _, _, terminated, truncated, _ = env.step(t % 4)
    if terminated or truncated:
      env.reset()
  with pytest.raises(ValueError, match="render_mode"), warnings.catch_warnings():
    warnings.simplefilter("ignore")  # gymnasium.make's own warning about the render mode
    gym.make("lakejax/FrozenLake-v1", render_mode="human")


@pytest.mark.parametrize("env_id,kwargs,limit", [
    ("FrozenLake-v1", {}, 100),
    ("FrozenLake8x8-v1", {}, 200),
    ("FrozenLake-v1", {"map_name": "8x8"}, 100),  # the limit follows the id, as in gymnasium
    ("FrozenLake-v1", {"max_episode_steps": 7}, 7),
])
def test_time_limit_truncates_at_the_same_step(env_id, kwargs, limit):
  def flags(full_id):
    env = gym.make(full_id, is_slippery=False, **kwargs)
    env.reset(seed=0)
    out = [env.step(0)[2:4] for _ in range(limit)]  # left from the corner: never ends
    return out

  out = flags("lakejax/" + env_id)
  assert out == flags(env_id)
  assert out[-1] == (False, True) and all(f == (False, False) for f in out[:-1])


def test_terminated_and_truncated_together_like_time_limit():
  # The goal reached on the last allowed step: TimeLimit sets both flags.
  for env_id in ("lakejax/FrozenLake-v1", "FrozenLake-v1"):
    env = gym.make(env_id, desc=["SG"], is_slippery=False, max_episode_steps=1)
    env.reset(seed=0)
    assert env.step(2)[1:4] == (1.0, True, True)


def test_vector_env_matches_sync_vector_gymnasium():
  kwargs = dict(num_envs=3, is_slippery=False, max_episode_steps=5)
  vec = gym.make_vec("lakejax/FrozenLake-v1", vectorization_mode="vector_entry_point", **kwargs)
  ref = gym.make_vec("FrozenLake-v1", vectorization_mode="sync", **kwargs)
  assert isinstance(vec, gymnasium_adapter.FrozenLakeVectorEnv)
  assert vec.single_observation_space == ref.single_observation_space
  assert vec.metadata["autoreset_mode"] == ref.metadata["autoreset_mode"]
  np.testing.assert_array_equal(vec.reset(seed=0)[0], ref.reset(seed=0)[0])
  # Deterministic lake, fixed actions: episodes end by holes, the goal-free wall bump (time
  # limit) and resets on the following step, at different steps for each env.
  actions = np.array([[0, 1, 2], [0, 1, 1], [0, 0, 1]] * 4)
  ended = np.zeros((2, 3), bool)
  for a in actions:
    got, want = vec.step(a), ref.step(a)
    for x, y in zip(got[:4], want[:4]):
      np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(got[4]["prob"], want[4]["prob"])
    ended |= np.stack([got[2], got[3]])
  assert ended[0].any() and ended[1].any()  # both kinds of episode end were compared


def test_vector_env_frequencies(gym_ref):
  vec = gym.make_vec("lakejax/FrozenLake-v1", num_envs=256,
                     vectorization_mode="vector_entry_point")
  model = gym_ref.model_of(gym.make("FrozenLake-v1"))
  counts = np.zeros((16, 4, 16), np.int64)
  rng = np.random.default_rng(0)
  obs, _ = vec.reset(seed=0)
  done = np.zeros(256, bool)
  for _ in range(60):
    actions = rng.integers(0, 4, 256)
    next_obs, _, terminated, truncated, _ = vec.step(actions)
    np.add.at(counts, (obs[~done], actions[~done], next_obs[~done]), 1)  # skip reset steps
    obs, done = next_obs, terminated | truncated
  p_value, dof = chi_square(counts, model.probs)
  assert dof >= 20 and p_value > SIGNIFICANCE
  assert chi_square(counts, np.roll(model.probs, -1, axis=1))[0] < SIGNIFICANCE


@pytest.mark.slow  # 2000 episodes stepped one call at a time from Python
def test_q_learning_written_for_gymnasium_learns(gym_ref):
  """Plain tabular Q-learning against the gymnasium API, unchanged from any tutorial."""
  env = gym.make("lakejax/FrozenLake-v1")
  rng = np.random.default_rng(0)
  q = np.zeros((env.observation_space.n, env.action_space.n))
  num_episodes, alpha, gamma = 2000, 0.1, 0.99
  env.reset(seed=0)
  # The action space has its own generator. Unseeded, exploration differed run to run: 30 runs
  # ended between 0.51 and 0.74, and one CI run at 0.336, so the test was not reproducible.
  env.action_space.seed(0)
  for episode in range(num_episodes):
    epsilon = max(0.05, 1.0 - episode / (0.6 * num_episodes))
    obs, _ = env.reset()
    done = False
    while not done:
      if rng.random() < epsilon:
        action = int(env.action_space.sample())
      else:
        action = int(rng.choice(np.flatnonzero(q[obs] == q[obs].max())))
      next_obs, reward, terminated, truncated, _ = env.step(action)
      target = reward + gamma * (0.0 if terminated else q[next_obs].max())
      q[obs, action] += alpha * (target - q[obs, action])
      obs, done = next_obs, terminated or truncated
  # The learnt policy is scored in gymnasium's own FrozenLake-v1 (its `P`, not lakejax's model):
  # a policy learnt in a lake other than that one scores low there. A uniform random policy
  # succeeds 0.015 of the time, the optimum 0.74; the learnt one does well above half as well.
  policy = np.eye(4)[np.argmax(q, axis=1)]
  greedy, _, _ = gym_ref.evaluate(gym_ref.model_of(gym.make("FrozenLake-v1")), policy, 100)
  assert greedy > 0.5, greedy
  # lakejax's exact evaluation of the adapter's lake agrees with gymnasium's model.
  np.testing.assert_allclose(lakejax.evaluate_policy(env.unwrapped.lake, policy).success, greedy,
                             atol=1e-5)


def test_registration_idempotent_and_bad_input():
  assert _warnings_of(gymnasium_adapter.register) == []
  assert _warnings_of(lambda: importlib.reload(lakejax)) == []
  with pytest.raises(ValueError, match="action must be"):
    env = gym.make("lakejax/FrozenLake-v1")
    env.reset(seed=0)
    env.unwrapped.step(4)
  with pytest.raises(ValueError, match="success_rate"):
    gym.make("lakejax/FrozenLake-v1", success_rate=1.5)
  with pytest.raises(ValueError, match="num_envs"):
    gym.make_vec("lakejax/FrozenLake-v1", num_envs=0, vectorization_mode="vector_entry_point")


@pytest.mark.slow  # a fresh Python process importing jax
def test_core_imports_and_registers_without_gymnax():
  """`import lakejax` never imports gymnax; `lakejax.gymnax_env` says what is missing."""
  code = "\n".join([
      "import sys",
      "sys.modules['gymnax'] = None  # blocked: any `import gymnax` raises ImportError",
      "import gymnasium as gym",
      "import lakejax",
      "env = gym.make('lakejax/FrozenLake-v1')",
      "env.reset(seed=0); env.step(1)",
      "try:",
      "  lakejax.gymnax_env(lakejax.make())",
      "except ImportError as e:",
      "  print('ImportError', e)",
  ])
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
  assert out.stdout.startswith("ImportError") and "gymnax" in out.stdout, out.stdout + out.stderr
