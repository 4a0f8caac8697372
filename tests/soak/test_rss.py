"""The soak report's RSS series: one sample of a controller per 30 s, on the faults' clock."""

from __future__ import annotations

from controller.soak.harness import rss_series


def test_one_sample_per_interval_and_the_last_on_the_faults_clock():
    t0 = 1000.0
    samples = [(t0 + t, 140 * 1024 + t) for t in (12.0, 20.0, 31.0, 45.0, 61.0, 64.5)]
    assert rss_series(samples, t0, 30.0) == [
        [12.0, 140.0],
        [31.0, 140.0],
        [61.0, 140.1],
        [64.5, 140.1],
    ]


def test_a_growth_shows_where_it_happened():
    t0 = 0.0
    samples = [(float(t), (140 + (40 if t >= 300 else 0)) * 1024) for t in range(10, 600, 5)]
    series = rss_series(samples, t0, 30.0)
    assert {mb for at, mb in series if at < 300} == {140.0}
    assert {mb for at, mb in series if at >= 300} == {180.0}
    assert [at for at, _ in series][:3] == [10.0, 30.0, 60.0]
    assert series[0][0] == 10.0 and series[-1][0] == 595.0


def test_no_samples_no_series():
    assert rss_series([], 0.0) == []
