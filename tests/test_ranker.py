import weakref
from collections.abc import Sequence

import numpy as np
import pytest
import torch

from sb3_rank2reward import Ranker, evaluate_ranker, fit_ranker
from sb3_rank2reward.metrics import spearman, value_order_correlation
from tests.conftest import ramp_images, ramp_trajectories


@pytest.mark.parametrize("loss", ["bce", "bt"])
@pytest.mark.parametrize("use_mixup", [True, False])
def test_ranker_learns_progress(loss, use_mixup):
    ranker, metrics = fit_ranker(ramp_trajectories(), loss=loss, use_mixup=use_mixup, n_steps=400,
                                 learning_rate=1e-3, progress_bar=False, val_trajectories=ramp_trajectories(seed=1))
    assert metrics["train_voc_mean"] > 0.9
    assert metrics["val_voc_mean"] > 0.9
    assert metrics["val_progress_last_frame"] > metrics["val_progress_first_frame"] + 0.2
    assert metrics["history"]["loss"][-1] < metrics["history"]["loss"][0]
    assert not any(p.requires_grad for p in ranker.parameters()), "a fitted ranker is frozen"


def test_bce_is_calibrated_to_time_fraction():
    ranker, _ = fit_ranker(ramp_trajectories(n=16), loss="bce", n_steps=1500, learning_rate=1e-3, progress_bar=False)
    traj = ramp_trajectories(seed=5)[0]
    progress = ranker.progress(traj)
    target = np.arange(len(traj)) / (len(traj) - 1)
    assert np.abs(progress - target).mean() < 0.15


def test_bt_is_anchored_at_start_frames():
    trajs = ramp_trajectories(n=16)
    ranker, _ = fit_ranker(trajs, loss="bt", n_steps=500, learning_rate=1e-3, progress_bar=False)
    starts = ranker.score(np.stack([t[0] for t in trajs])).numpy()
    assert abs(starts.mean()) < 1e-4
    assert ranker.score(np.stack([t[-1] for t in trajs])).numpy().mean() > 1.0


def test_same_seed_same_ranker_different_seed_different_ranker():
    def fit(seed):
        return fit_ranker(ramp_trajectories(), n_steps=50, seed=seed, progress_bar=False)[0]

    a, b, c = fit(3), fit(3), fit(4)
    states = ramp_trajectories(seed=9)[0]
    assert torch.equal(a.score(states), b.score(states))
    assert not torch.equal(a.score(states), c.score(states))


@pytest.mark.parametrize("channels_last", [True, False])
def test_image_ranker(channels_last):
    trajs = ramp_images(channels_last=channels_last)
    ranker, metrics = fit_ranker(trajs, n_steps=150, learning_rate=1e-3, hidden_sizes=(32,), progress_bar=False)
    assert ranker.spec.kind == "image" and ranker.spec.layout == ("hwc" if channels_last else "chw")
    assert metrics["train_voc_mean"] > 0.9


def test_dict_observation_key():
    trajs = [{"state": t, "other": np.zeros((len(t), 2), np.float32)} for t in ramp_trajectories()]
    ranker, metrics = fit_ranker(trajs, key="state", n_steps=300, learning_rate=1e-3, progress_bar=False)
    assert ranker.spec.key == "state"
    assert metrics["train_voc_mean"] > 0.9
    with pytest.raises(ValueError, match="say which one to use with key="):
        fit_ranker(trajs, n_steps=1, progress_bar=False)
    with pytest.raises(ValueError, match="no key 'missing'"):
        fit_ranker(trajs, key="missing", n_steps=1, progress_bar=False)


def test_bad_expert_sets_are_refused():
    with pytest.raises(ValueError, match="empty"):
        fit_ranker([], n_steps=1, progress_bar=False)
    with pytest.raises(ValueError, match=r"\[1\] has 1 frame"):
        fit_ranker([np.zeros((5, 3), np.float32), np.zeros((1, 3), np.float32)], n_steps=1, progress_bar=False)
    nan = ramp_trajectories()
    nan[2][4, 1] = np.nan
    with pytest.raises(ValueError, match=r"expert trajectories\[2\] contain NaN.*index 4"):
        fit_ranker(nan, n_steps=1, progress_bar=False)
    with pytest.raises(ValueError, match="shape"):
        fit_ranker([np.zeros((5, 3), np.float32), np.zeros((5, 4), np.float32)], n_steps=1, progress_bar=False)
    with pytest.raises(ValueError, match="dtype bool"):
        fit_ranker([np.zeros((5, 3), bool)], n_steps=1, progress_bar=False)
    with pytest.raises(ValueError, match="neither HWC nor CHW"):
        fit_ranker([np.zeros((5, 8, 8, 7), np.uint8)], n_steps=1, progress_bar=False)


def test_scoring_wrong_input_is_refused(pendulum_ranker):
    with pytest.raises(ValueError, match=r"shape \(4,\) per state, the network expects \(3,\)"):
        pendulum_ranker.score(np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        pendulum_ranker.score(np.array([[0.0, np.nan, 1.0]], np.float32))
    image_ranker = fit_ranker(ramp_images(), n_steps=1, hidden_sizes=(8,), progress_bar=False)[0]
    with pytest.raises(ValueError, match="must be uint8 images, got dtype float32"):
        image_ranker.score(np.zeros((1, 16, 16, 3), np.float32))


def test_batched_scores_match_single_scores(pendulum_ranker, pendulum_demos):
    states = pendulum_demos["states"][0]
    batched = pendulum_ranker.score(states).numpy()
    single = np.array([pendulum_ranker.score(s[None]).item() for s in states])
    np.testing.assert_allclose(batched, single, atol=1e-5)


def test_rank_metrics():
    assert value_order_correlation(np.arange(10.0)) == pytest.approx(1.0)
    assert value_order_correlation(-np.arange(10.0)) == pytest.approx(-1.0)
    assert spearman(np.array([1, 2, 2, 3]), np.array([1, 2, 3, 4])) == pytest.approx(0.9486832980505138)
    assert isinstance(Ranker, type)


def test_a_ranker_that_learned_nothing_is_reported():
    frames = [np.full((6, 32, 32, 3), 100, dtype=np.uint8) for _ in range(3)]  # nothing changes along the videos
    with pytest.warns(UserWarning, match=r"same score.*weight decay \(0.0001\).*--weight-decay 0"):
        _, metrics = fit_ranker(frames, n_steps=2, batch_size=4, progress_bar=False)
    assert metrics["train_score_std"] < 1e-4


def test_frames_too_small_for_the_cnn_get_a_clear_error():
    with pytest.raises(ValueError, match="too small for the CNN"):
        fit_ranker([np.zeros((4, 6, 6, 3), dtype=np.uint8)] * 2, n_steps=1, progress_bar=False)


@pytest.mark.parametrize("learning_rate", [float("inf"), float("nan"), 0.0, -1e-3])
def test_a_learning_rate_no_fit_can_have_is_refused(learning_rate):
    with pytest.raises(ValueError, match=f"learning_rate must be positive, not {learning_rate}"):
        fit_ranker(ramp_trajectories(), n_steps=1, learning_rate=learning_rate, progress_bar=False)


def test_a_diverged_fit_is_refused_and_its_last_good_checkpoint_kept(tmp_path, monkeypatch):
    from sb3_rank2reward.ranker import RankerTrainer

    original = RankerTrainer.step

    def diverge_at_step_5(self, step, *args):
        result = original(self, step, *args)
        if step == 5:
            with torch.no_grad():
                next(self.ranker.parameters()).fill_(float("nan"))  # as an overflowing update leaves them
        return result

    monkeypatch.setattr(RankerTrainer, "step", diverge_at_step_5)
    checkpoint = tmp_path / "fit.pt"
    with pytest.raises(ValueError, match=r"diverged \(its weights became NaN or infinite by step 8\): the learning "
                                         r"rate 0\.0001 is likely too high"):
        fit_ranker(ramp_trajectories(), n_steps=10, checkpoint_path=checkpoint, checkpoint_every=4,
                   progress_bar=False)
    state = torch.load(checkpoint, weights_only=True)
    assert state["step"] == 4 and all(torch.isfinite(t).all() for t in state["model"].values())


def test_scores_that_overflow_are_an_error_not_a_ranker():
    from sb3_rank2reward.ranker import warn_if_constant

    with pytest.raises(ValueError, match=r"diverged \(its (weights|scores) .*: the learning rate 10000 is likely"):
        fit_ranker(ramp_images(), n_steps=5, learning_rate=1e4, hidden_sizes=(8,), progress_bar=False)
    with pytest.raises(ValueError, match=r"diverged \(its scores of the training frames are NaN or infinite\)"):
        warn_if_constant({"train_score_std": float("nan"), "learning_rate": 1e4})


def test_an_empty_fit_checkpoint_says_so(tmp_path):
    checkpoint = tmp_path / "fit.pt"
    checkpoint.write_bytes(b"")
    with pytest.raises(ValueError, match=r"fit\.pt: cannot resume from this checkpoint \(empty file\)"):
        fit_ranker(ramp_trajectories(), n_steps=2, checkpoint_path=checkpoint, progress_bar=False)
    torch.save(torch.zeros(2), checkpoint)
    with pytest.raises(ValueError, match=r"cannot resume from this checkpoint \(it holds a Tensor"):
        fit_ranker(ramp_trajectories(), n_steps=2, checkpoint_path=checkpoint, progress_bar=False)


def test_scoring_an_empty_batch_or_a_tensor(pendulum_ranker, pendulum_demos):
    assert pendulum_ranker.score(np.zeros((0, 3), np.float32)).shape == (0,)
    states = pendulum_demos["states"][0]
    torch.testing.assert_close(pendulum_ranker.score(torch.from_numpy(states)), pendulum_ranker.score(states))
    with pytest.raises(ValueError, match=r"shape \(5,\) per state"):
        pendulum_ranker.score(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="NaN"):
        pendulum_ranker.progress(torch.full((2, 3), float("nan")))


@pytest.mark.parametrize("setting", [dict(n_steps=5.0), dict(batch_size=True), dict(checkpoint_every=0),
                                     dict(log_every=0)])
def test_counts_that_are_not_positive_integers_are_refused(setting):
    name, value = next(iter(setting.items()))
    with pytest.raises(ValueError, match=f"{name} must be a positive integer, not {value!r}"):
        fit_ranker(ramp_trajectories(), progress_bar=False, **{"n_steps": 1, **setting})


def test_one_trajectory_passed_as_one_array_is_named():
    with pytest.raises(ValueError, match=r"one array of shape \(30, 3\): pass a list of trajectories"):
        fit_ranker(ramp_trajectories()[0], n_steps=1, progress_bar=False)


def test_evaluate_ranker_checks_its_trajectories(pendulum_ranker, pendulum_demos):
    states = pendulum_demos["states"]
    with pytest.raises(ValueError, match="the set is empty"):
        evaluate_ranker(pendulum_ranker, [])
    with pytest.raises(ValueError, match="has 1 frame"):
        evaluate_ranker(pendulum_ranker, [states[0][:1]])
    with pytest.raises(ValueError, match="fitted on plain arrays"):
        evaluate_ranker(pendulum_ranker, [{"state": states[0]}])
    with pytest.raises(ValueError, match=r"shape \(2,\) \(vector\), the ranker takes \(3,\)"):
        evaluate_ranker(pendulum_ranker, [states[0][:, :2]])
    key_ranker, _ = fit_ranker([{"state": s} for s in states], key="state", n_steps=5, progress_bar=False)
    assert evaluate_ranker(key_ranker, [{"state": s} for s in states]) == evaluate_ranker(key_ranker, states)


def test_evaluate_ranker_reads_a_lazy_sequence_one_trajectory_at_a_time(pendulum_ranker, pendulum_demos):
    """Checked and scored as each is read: a sequence that loads its trajectories on access is never all held."""
    states = pendulum_demos["states"][:6]
    alive: list = []

    class Lazy(Sequence):
        def __len__(self):
            return len(states)

        def __getitem__(self, i):
            if isinstance(i, slice):
                raise TypeError("not sliced")
            array = states[i].copy()
            alive.append(weakref.ref(array))
            assert sum(ref() is not None for ref in alive) <= 2, "more than one trajectory held at a time"
            return array

    assert evaluate_ranker(pendulum_ranker, Lazy()) == evaluate_ranker(pendulum_ranker, states)
    bad = [states[0], states[1][:, :2]]
    with pytest.raises(ValueError, match=r"trajectories\[1\] have states of shape \(2,\)"):
        evaluate_ranker(pendulum_ranker, bad)
