"""The Gymnasium environments (pamarm.envs): the checker, seeding, the laws as policies against
``pamarm simulate``, the vectorised environment against the single one and its autoreset."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pamarm.envs  # noqa: F401 (registers the environments)
from pamarm.envs.arm import BrakeStepEnv, MuscleArmEnv
from pamarm.envs.core import OBSERVATION_NAMES
from pamarm.envs.policies import LawPolicy, evaluate, run_episode
from pamarm.envs.vector import BrakeStepVectorEnv
from pamarm.errors import ParameterError
from pamarm.units import RAD_PER_DEG

#: a short episode for the tests that need no whole step response
SHORT = 0.2
#: a distribution the tests draw from (loads, targets and stiffnesses around the paper's case)
SPREAD = {"load_n": (0.0, 12.0), "target_deg": (40.0, 75.0), "stiffness_nm_per_deg": (0.08, 0.15)}


@pytest.mark.parametrize("env_id", sorted(pamarm.envs.ENV_IDS))
@pytest.mark.parametrize("observation", ["box", "dict"])
def test_check_env_passes_without_warnings(env_id, observation):
    env = gym.make(env_id, observation=observation, duration=SHORT, scenarios=SPREAD)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings (spaces, dtypes, determinism) fail the test
        check_env(env.unwrapped)
    assert env.spec.id == env_id
    if observation == "dict":
        assert set(env.observation_space.spaces) == set(OBSERVATION_NAMES)


def test_the_module_form_of_the_id_and_the_vector_entry_point():
    env = gym.make("pamarm.envs:pamarm/BrakeStep-v0", duration=SHORT)
    assert isinstance(env.unwrapped, BrakeStepEnv)
    envs = gym.make_vec("pamarm/BrakeStep-v0", num_envs=3, vectorization_mode="vector_entry_point", duration=SHORT)
    assert isinstance(envs, BrakeStepVectorEnv) and envs.observation_space.shape == (3, 7)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def _rollout(env, seed, steps=60):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [obs.copy()]
    rewards = []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(0, 1, env.action_space.shape))
        out.append(obs.copy())
        rewards.append(reward)
    return info["scenario"], np.array(out), np.array(rewards)


def test_seeded_resets_are_reproducible_with_scenarios_and_sensor_noise():
    noisy = {"sensors.angle_noise": 1e-3, "sensors.force_noise": 0.5, "sensors.pressure_noise": 200.0}
    a = MuscleArmEnv(scenarios=SPREAD, overrides=noisy, duration=SHORT)
    b = MuscleArmEnv(scenarios=SPREAD, overrides=noisy, duration=SHORT)
    sa, oa, ra = _rollout(a, seed=7)
    sb, ob, rb = _rollout(b, seed=7)
    assert sa == sb
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    sc, oc, _ = _rollout(a, seed=8)
    assert sc != sa  # another seed, another scenario
    # the same scenario and actions but other noise: the readings differ, the plant's path hardly
    c = MuscleArmEnv(scenarios=sa, overrides=noisy, duration=SHORT)
    _, od, _ = _rollout(c, seed=9)
    assert not np.array_equal(od, oa)
    assert np.abs(od[:, 0] - oa[:, 0]).max() < 0.01


def test_the_scenario_drawn_sets_the_task():
    env = BrakeStepEnv(scenarios=SPREAD, duration=SHORT)
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        s = info["scenario"]
        assert 0.0 <= s["load_n"] <= 12.0 and 40.0 <= s["target_deg"] <= 75.0
        assert obs[6] == pytest.approx(s["target_deg"] * RAD_PER_DEG, rel=1e-6)  # the target entry, in rad
        assert env.episode.rig.task.load == s["load_n"]


@pytest.fixture(scope="module")
def paper_runs():
    """pamarm simulate's paper case, for the energy law and the brake off."""
    import pamarm

    return {law: pamarm.simulate(law=law) for law in ("energy", "none")}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_the_papers_law_as_a_policy_gives_the_metrics_of_simulate(paper_runs, dtype):
    env = gym.make("pamarm/BrakeStep-v0", dtype=dtype)
    r = run_episode(env, LawPolicy(env, "energy"), seed=0)
    sim = paper_runs["energy"].metrics
    assert r["steps"] == 6000 and r["status"] == "ok"
    # one action per control sample, from the frame of that sample: the kernel's sampling exactly;
    # float32 observations and actions round the law's inputs and output by 1e-7 relative
    tol = 1e-12 if dtype is np.float64 else 1e-6
    for key in ("speed_integral_rad", "difference_area_rad_s", "overshoot_deg", "settling_time_s", "brake_energy_j",
                "peak_brake_torque_nm"):
        assert r[key] == pytest.approx(sim[key], rel=tol, abs=tol), key
    # the return is −(J_v + J_e) with the default weights
    assert -r["return"] == pytest.approx(sim["speed_integral_rad"] + sim["difference_area_rad_s"], rel=1e-9)


def test_the_whole_controller_as_a_policy_in_muscle_arm(paper_runs):
    env = MuscleArmEnv(dtype=np.float64, duration=1.0)
    r = run_episode(env, LawPolicy(env, "energy"), seed=0)
    theta = paper_runs["energy"]["theta"][:1001]
    from pamarm.metrics import step_metrics

    want = step_metrics(np.arange(1001) * 1e-3, theta, 60 * RAD_PER_DEG, 0.0)
    assert r["speed_integral_rad"] == pytest.approx(want["speed_integral_rad"], rel=1e-12)
    assert r["difference_area_rad_s"] == pytest.approx(want["difference_area_rad_s"], rel=1e-12)


def test_acting_every_n_samples_holds_the_command_and_keeps_the_metrics_sampled(paper_runs):
    env = BrakeStepEnv(dtype=np.float64, act_every=10)
    r = run_episode(env, LawPolicy(env, "energy"), seed=0)
    assert r["steps"] == 600
    sim = paper_runs["energy"].metrics
    # the law sees every tenth sample: the run differs, but little, and still far from the brake off
    assert r["speed_integral_rad"] == pytest.approx(sim["speed_integral_rad"], rel=0.05)
    assert r["speed_integral_rad"] < 0.6 * paper_runs["none"].metrics["speed_integral_rad"]
    with pytest.raises(ParameterError, match="act_every = 7"):
        BrakeStepEnv(act_every=7, duration=0.1)


def test_the_brake_only_resists_whatever_the_action():
    env = BrakeStepEnv(duration=1.0, dtype=np.float64)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(1000):
        env.step(rng.uniform(-1.0, 2.0, 1))  # out-of-range commands are clipped to [0, 1]
    trace = env.batch.trace[0]
    assert np.all(np.diff(trace[:, 4]) <= 1e-12)  # the brake's work never increases
    assert np.all(trace[:, 3] <= env.max_voltage) and np.all(trace[:, 3] >= 0.0)


def test_the_energy_cost_is_the_coils_joule_energy():
    env = BrakeStepEnv(duration=SHORT, dtype=np.float64, speed_weight=0.0, error_weight=0.0, energy_weight=1.0)
    rig = env.rig
    env.reset(seed=0)
    _, reward, *_ = env.step(np.array([1.0]))
    # full command: the full yield torque, the rated current: R I² T
    assert -reward == pytest.approx(rig.brake.coil_resistance * rig.brake.rated_current ** 2 * 1e-3, rel=1e-9)
    _, reward, *_ = env.step(np.array([0.0]))
    assert reward == 0.0


def test_evaluate_scores_laws_as_compare_does(paper_runs):
    env = BrakeStepEnv(dtype=np.float64)
    rows = evaluate(env, {"energy": LawPolicy(env, "energy")}, episodes=1, seed=0)
    (row,) = rows
    sim, off = paper_runs["energy"].metrics, paper_runs["none"].metrics
    assert row["jv_ratio"] == pytest.approx(sim["speed_integral_rad"] / off["speed_integral_rad"], rel=1e-12)
    assert row["je_ratio"] == pytest.approx(sim["difference_area_rad_s"] / off["difference_area_rad_s"], rel=1e-12)


def test_the_vector_env_steps_each_copy_as_the_single_env():
    n, horizon = 4, 40
    single = BrakeStepEnv(duration=horizon * 1e-3, scenarios=SPREAD, dtype=np.float64)
    vec = BrakeStepVectorEnv(n, duration=horizon * 1e-3, scenarios=SPREAD, dtype=np.float64)
    obs, _ = vec.reset(seed=3)
    episodes = [vec.batch.episodes[i].scenario for i in range(n)]
    assert len(set(episodes)) == n  # every copy drew its own scenario
    rng = np.random.default_rng(0)
    actions = rng.uniform(0, 1, (horizon + 3, n, 1))
    vec_obs = [obs]
    for k in range(horizon + 3):
        obs, rewards, terminated, truncated, info = vec.step(actions[k])
        vec_obs.append(obs)
        if k == horizon - 1:
            assert truncated.all() and not terminated.any()
        elif k == horizon:  # NEXT_STEP: the step after the last one resets, with reward 0
            assert not truncated.any() and not terminated.any() and np.all(rewards == 0.0)
            assert np.all(info["time_s"] == 0.0)
        else:
            assert not truncated.any()
    for i in range(n):
        o, _ = single.reset(options={"scenario": episodes[i]})
        np.testing.assert_array_equal(o, vec_obs[0][i])
        for k in range(horizon):
            o, *_ = single.step(actions[k, i])
            np.testing.assert_array_equal(o, vec_obs[k + 1][i])


def test_bad_arguments_name_the_argument():
    with pytest.raises(ParameterError, match="unknown key 'mass'"):
        BrakeStepEnv(scenarios={"mass": 1.0})
    with pytest.raises(ParameterError, match="load_n"):
        BrakeStepEnv(scenarios={"load_n": (5.0, 1.0)})
    with pytest.raises(ParameterError, match="observation = 'image'"):
        BrakeStepEnv(observation="image")
    with pytest.raises(ParameterError, match="energy_weight"):
        BrakeStepEnv(energy_weight=-1.0)
    with pytest.raises(ParameterError, match="num_envs"):
        BrakeStepVectorEnv(0)
    with pytest.raises(ParameterError, match="no feasible scenario"):
        # far too soft for 120 N at 90 deg: the controller cannot hold any draw
        BrakeStepEnv(scenarios={"load_n": 120.0, "target_deg": 90.0, "stiffness_nm_per_deg": 0.001}).reset(seed=0)
    with pytest.raises(ParameterError, match="unknown brake law"):
        LawPolicy(BrakeStepEnv(duration=SHORT), "magic")


def test_a_fixed_scenario_matches_the_rigs_own_case():
    env = BrakeStepEnv(duration=SHORT)
    _, info = env.reset(seed=0)
    assert info["scenario"] == pytest.approx({"load_n": 9.6, "target_deg": 60.0, "stiffness_nm_per_deg": 0.1})
    assert env.episode.p_target == pytest.approx((196.1e3, 70.8e3), abs=100.0)  # model_spec §4's pressures
