"""The method table (fit/methods.py): one record per method, applied once by ``preset``,
so a config's stages are exactly what runs and what the results record."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from handmotion.evaluate.simulate import SimConfig, simulate
from handmotion.fit import fit, preset
from handmotion.fit.config import config_to_dict, default_stages
from handmotion.fit.methods import METHOD_TABLE, METHODS, apply_method, get_method
from handmotion.hand import load_hand_model
from handmotion.motion.synth import generate_motion
from handmotion.prior.baselines import NoPrior


def test_table_names_and_lookup():
    assert METHODS == ("per-frame", "slerp", "no-prior", "pca", "gmm", "stage1", "hmp")
    assert get_method("hmp").prior == "default"
    with pytest.raises(ValueError, match="unknown method 'magic'"):
        get_method("magic")
    with pytest.raises(ValueError, match="a prior is loaded exactly when"):
        dataclasses.replace(get_method("stage1"), prior="pca")


@pytest.mark.parametrize("method", METHODS)
def test_preset_stages_are_what_runs(method):
    base = default_stages()
    stages = preset("default", method=method).stages
    record = get_method(method)
    names = [s.name for s in stages]
    assert names == {"none": [], "without-latent": ["stage1"], "all": ["stage1", "stage2"]}[record.stages]
    for s in stages:
        ref = next(b for b in base if b.name == s.name)
        assert s.weights.prior == pytest.approx(ref.weights.prior * record.prior_weight_scale)
        assert s.weights.pose_smooth == (ref.weights.pose_smooth if record.pose_smoothness else 0.0)
        assert s.weights.kp2d == ref.weights.kp2d and s.iterations == ref.iterations
        keeps = record.pose_residual and "pose_residual" in ref.variables
        assert ("pose_residual" in s.variables) == keeps
        assert (s.weights.residual, s.weights.residual_smooth) == \
               ((ref.weights.residual, ref.weights.residual_smooth) if record.pose_residual else (0.0, 0.0))


def test_baseline_weights_as_measured():
    s2 = {m: preset("default", method=m).stages[-1].weights for m in ("hmp", "pca", "gmm", "no-prior")}
    assert (s2["hmp"].prior, s2["hmp"].pose_smooth) == (3.0, 0.0)
    assert (s2["pca"].prior, s2["pca"].pose_smooth) == (pytest.approx(0.03), 0.0)
    assert (s2["gmm"].prior, s2["gmm"].pose_smooth) == (pytest.approx(3e-4), 1.0)
    assert (s2["no-prior"].prior, s2["no-prior"].pose_smooth) == (0.0, 1.0)


@pytest.mark.parametrize("name", ["paper", "default", "fast"])
def test_iteration_override_changes_iterations_only(name):
    plain = preset(name, method="hmp")
    short = preset(name, method="hmp", iterations=(4, 5))
    assert [s.iterations for s in short.stages] == [4, 5]
    assert [dataclasses.replace(s, iterations=0) for s in short.stages] == \
           [dataclasses.replace(s, iterations=0) for s in plain.stages]
    assert (short.preset, short.shape_prior_centre) == (plain.preset, plain.shape_prior_centre)


def test_only_the_clip_priors_keep_a_pose_residual():
    """The residual corrects a decoded clip (VAE, PCA); the per-frame priors' latent is the pose."""
    s2 = dataclasses.replace(default_stages()[1], variables=default_stages()[1].variables + ("pose_residual",))
    kept = {m.name for m in METHOD_TABLE if m.stages == "all" and "pose_residual" in apply_method((s2,), m)[0].variables}
    assert kept == {"hmp", "pca"}
    with pytest.raises(ValueError, match="needs 'latent'"):
        dataclasses.replace(default_stages()[0], variables=("transl", "pose_residual"))


def test_config_must_match_its_method():
    with pytest.raises(ValueError, match="frees the latent|exactly when"):
        dataclasses.replace(preset("default", method="hmp"), method="stage1")
    assert apply_method(default_stages(), get_method("per-frame")) == ()


def test_fit_records_what_ran():
    model = load_hand_model("openhand")
    sim = simulate(generate_motion(40, 10**9 + 77), model, seed=1, config=SimConfig(missing_fraction=0.2))
    config = preset("fast", method="no-prior", iterations=(3, 3))
    result = fit(sim.observations, prior=NoPrior(), config=config, model=model)
    recorded = result.motion.meta["fit_config"]
    # simulated evidence has no handedness score: the ramp is recorded as not run
    assert recorded == config_to_dict(dataclasses.replace(config, handedness_ramp=None))
    assert config.handedness_ramp is not None
    assert recorded["method_record"]["name"] == "no-prior"
    assert [s["name"] for s in recorded["stages"]] == [r.name for r in result.stages] == ["stage1", "stage2"]
    assert "prior" not in result.stages[-1].final and "pose_smooth" in result.stages[-1].final
    per_frame = fit(sim.observations, config=preset("fast", method="per-frame"), model=model)
    assert per_frame.stages == [] and not bool(per_frame.motion.valid.all())
    assert torch.equal(per_frame.motion.valid, per_frame.init.present)


def test_one_time_base_for_smoothness():
    from handmotion.fit.evidence import Evidence
    from handmotion.fit.losses import rotation_smoothness_loss, translation_smoothness_loss

    model = load_hand_model("openhand")
    sim = simulate(generate_motion(20, 10**9 + 78), model, seed=2, config=SimConfig())
    obs = sim.observations
    uniform = Evidence.from_observations(obs)
    assert torch.allclose(uniform.frame_rate, torch.full((19,), obs.fps, dtype=torch.float64))
    transl = torch.randn(20, 3, dtype=torch.float64)
    assert torch.allclose(translation_smoothness_loss(transl, uniform.frame_rate), translation_smoothness_loss(transl, obs.fps))
    # a dropped frame doubles one time step: its squared velocity term is a quarter
    times = obs.timestamps.copy()
    times[10:] += 1.0 / obs.fps
    skipped = Evidence.from_observations(obs.replace(timestamps=times))
    rate = skipped.frame_rate
    assert rate[9] == pytest.approx(obs.fps / 2) and rate[10] == pytest.approx(obs.fps)
    R = torch.linalg.matrix_exp(torch.cross(torch.randn(20, 3, dtype=torch.float64)[..., None].expand(-1, -1, 3),
                                            torch.eye(3, dtype=torch.float64).expand(20, -1, -1), dim=-2) * 0.1)
    assert rotation_smoothness_loss(R, rate) < rotation_smoothness_loss(R, obs.fps)


def test_detect_and_fit_split_tracks_alike_and_fast_means_the_same():
    import inspect

    from handmotion.constants import MAX_GAP_S
    from handmotion.observe.detect import detect
    from handmotion.observe.tracking import link_tracks
    from handmotion.pipeline import RunOptions

    assert RunOptions().max_gap_s == MAX_GAP_S
    assert inspect.signature(detect).parameters["max_gap_s"].default == MAX_GAP_S
    assert inspect.signature(link_tracks).parameters["max_gap_s"].default == MAX_GAP_S
    assert RunOptions(fast=True).detector_complexity == 0 and RunOptions().detector_complexity == 1
    assert RunOptions(fast=True, model_complexity=1).detector_complexity == 1
