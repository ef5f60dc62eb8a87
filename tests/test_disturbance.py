import numpy as np
import pytest

from swarm.model.disturbance import Disturbance, DisturbanceSpec


def test_sinusoid_matches_spec_formula():
    dist = Disturbance(DisturbanceSpec(model="sinusoid"), np.random.default_rng(0))
    for t in (0.0, 7.5, 100.0):
        d = dist.sample(t, np.array([1, 2, 3]))
        for i, row in zip((1, 2, 3), d, strict=True):
            assert np.allclose(
                row, 0.1 * np.array([np.sin(0.1 * t + 1.3 * i), np.sin(0.2 * t + 0.7 + 2.1 * i)])
            )


def test_constant_alternates_along_the_chain():
    d = Disturbance(DisturbanceSpec(model="constant"), np.random.default_rng(0)).sample(
        3.0, np.array([1, 2, 3])
    )
    assert np.allclose(d, [[0.1, -0.1], [-0.1, 0.1], [0.1, -0.1]])


@pytest.mark.parametrize("model", ["none", "constant", "sinusoid", "random", "gust"])
def test_bounded_by_d_max(model):
    spec = DisturbanceSpec(
        model=model, amplitude=(0.5, 0.5), constant=(0.4, 0.4), d_max=(0.1, 0.05)
    )
    dist = Disturbance(spec, np.random.default_rng(3))
    for t in np.arange(0, 100, 0.5):
        d = dist.sample(t, np.arange(1, 6))
        assert np.all(np.abs(d[:, 0]) <= 0.1) and np.all(np.abs(d[:, 1]) <= 0.05)


def test_random_is_seeded_and_independent_of_fleet():
    a = Disturbance(DisturbanceSpec(model="random"), np.random.default_rng(42))
    b = Disturbance(DisturbanceSpec(model="random"), np.random.default_rng(42))
    da = [a.sample(t, np.array([1, 2, 3])) for t in range(5)]
    db = [b.sample(t, np.array([2])) for t in range(5)]  # UAV 2 alone
    assert all(np.allclose(x[1], y[0]) for x, y in zip(da, db, strict=True))
    c = Disturbance(DisturbanceSpec(model="random"), np.random.default_rng(43))
    assert not np.allclose(da[0], c.sample(0, np.array([1, 2, 3])))


def test_gust_shape():
    spec = DisturbanceSpec(
        model="gust", amplitude=(0.1, 0.0), gust_start_s=10.0, gust_duration_s=4.0
    )
    dist = Disturbance(spec, np.random.default_rng(0))
    assert dist.sample(9.0, np.array([1]))[0, 0] == 0.0
    assert np.isclose(dist.sample(12.0, np.array([1]))[0, 0], 0.1)  # peak at mid-gust
    assert np.isclose(dist.sample(11.0, np.array([1]))[0, 0], 0.05)
    assert dist.sample(15.0, np.array([1]))[0, 0] == 0.0


def test_unknown_model_rejected():
    with pytest.raises(ValueError, match=r"disturbance\.model"):
        Disturbance(DisturbanceSpec(model="storm"), np.random.default_rng(0))


@pytest.mark.parametrize("model", ["none", "constant", "sinusoid", "gust"])
def test_at_times_is_sample_at_each_time(model):
    """The plant's stage evaluation (M times at once) equals the per-time formula."""
    spec = DisturbanceSpec(model=model, gust_start_s=1.0, gust_duration_s=3.0,
                           amplitude=(0.3, 0.2), d_max=(0.25, 0.1))  # fmt: skip
    dist = Disturbance(spec, np.random.default_rng(0))
    ids = np.array([1, 2, 5])
    t = np.linspace(0.0, 5.0, 23)
    got = dist.at_times(t, ids)
    assert got.shape == (23, 3, 2)
    for m, tm in enumerate(t):
        np.testing.assert_allclose(got[m], dist.sample(tm, ids), rtol=0, atol=1e-15)
    if model == "sinusoid":  # the formula, by hand, clipped to d_max
        i = ids[None, :]
        want_v = np.clip(0.3 * np.sin(0.1 * t[:, None] + 1.3 * i), -0.25, 0.25)
        want_w = np.clip(0.2 * np.sin(0.2 * t[:, None] + 0.7 + 2.1 * i), -0.1, 0.1)
        np.testing.assert_allclose(got[..., 0], want_v, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got[..., 1], want_w, rtol=0, atol=1e-15)
    if model == "gust":
        tau = (t - 1.0) / 3.0
        shape = np.where((tau >= 0) & (tau <= 1), 0.5 * (1 - np.cos(2 * np.pi * tau)), 0.0)
        np.testing.assert_allclose(got[:, 0, 0], np.minimum(0.3 * shape, 0.25), atol=1e-15)


def test_which_models_vary_within_a_sample():
    """sinusoid and gust are functions of t (evaluated at every RK4 stage); none and constant
    are constants; random is one draw per sample and has no value at an arbitrary t."""
    flags = {m: Disturbance(DisturbanceSpec(model=m), np.random.default_rng(0)).time_varying
             for m in ("none", "constant", "sinusoid", "random", "gust")}  # fmt: skip
    assert flags == {"none": False, "constant": False, "sinusoid": True, "random": False,
                     "gust": True}  # fmt: skip
    dist = Disturbance(DisturbanceSpec(model="random"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="random"):
        dist.at_times(np.array([0.0]), np.array([1]))
