"""The soak report's RSS series: one sample of a controller per 30 s, on the faults' clock."""

from __future__ import annotations

from controller.soak.harness import RSS_SETTLE_S, rss_series, settled_rss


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


def test_growth_is_counted_from_the_settled_session_not_the_start_up():
    started, session = 100.0, 112.0
    samples = [(started + t, (80 if t < 20 else 150) * 1024) for t in range(10, 200, 2)]
    settled = settled_rss(samples, started, session)
    assert settled[0][0] >= session + RSS_SETTLE_S
    assert {kb for _, kb in settled} == {150 * 1024}


def test_a_process_that_never_settled_is_counted_from_ten_seconds():
    samples = [(100.0 + t, 140 * 1024) for t in (5.0, 10.0, 15.0)]
    assert settled_rss(samples, 100.0, None) == samples[1:]
    assert settled_rss(samples, 100.0, 110.0) == samples[1:]  # died before settling
