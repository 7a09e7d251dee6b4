"""Max, AUC (eq. 12) and Norm, including the paper's Table I test vector."""

import pytest

from torchrl_sherpa.metrics import auc, max_success, norm_scores
from torchrl_sherpa.metrics import wilson_interval

TASKS = ["FetchReach", "FetchPush", "FetchPickPlace", "FetchSlide", "PandaPush", "PandaPick"]
# Table I AUC columns ("<0.01" read as 0) and the Norm column
TABLE_I = {
    "GAIL": ([39.86, 5.82, 3.42, 2.46, 8.70, 4.37], 0.117),
    "AIRL": ([98.96, 37.22, 22.13, 0.25, 8.14, 4.07], 0.304),
    "IQ-Learn": ([2.15, 4.20, 2.46, 0.29, 11.04, 9.85], 0.054),
    "ValueDICE": ([72.46, 28.21, 7.17, 12.49, 49.27, 73.60], 0.451),
    "DemoDICE": ([99.82, 6.41, 3.82, 1.38, 26.24, 62.82], 0.347),
    "TD3": ([17.98, 0.02, 0.01, 0.15, 0.01, 0.0], 0.031),
    "SAC": ([0.0, 0.04, 0.03, 0.08, 7.63, 3.11], 0.019),
    "RLingua": ([98.84, 85.35, 45.82, 3.06, 42.99, 43.68], 0.584),
    "SHERPA": ([96.99, 82.25, 84.64, 43.80, 96.35, 95.54], 0.989),
}


def test_norm_reproduces_table_i():
    table = {m: dict(zip(TASKS, aucs)) for m, (aucs, _) in TABLE_I.items()}
    norm = norm_scores(table)
    for method, (_, expected) in TABLE_I.items():
        assert norm[method] == pytest.approx(expected, abs=0.002), method


def test_auc_eq12():
    assert auc([0, 100], [0.0, 1.0]) == pytest.approx(50.0)
    assert auc([0, 50, 100], [1.0, 1.0, 1.0]) == pytest.approx(100.0)
    # a curve that stops early holds its last value up to T_max
    assert auc([0, 50], [0.0, 1.0], t_max=100) == pytest.approx(75.0)
    # a first evaluation after 0 holds its value back to 0
    assert auc([50, 100], [0.5, 0.5]) == pytest.approx(50.0)
    with pytest.raises(ValueError):
        auc([], [])


def test_max_is_mean_of_per_seed_peaks():
    assert max_success([[0.0, 1.0, 0.5], [0.2, 0.6]]) == pytest.approx(80.0)


def test_wilson():
    lo, hi = wilson_interval(500, 500)
    assert hi == pytest.approx(1.0) and 0.99 < lo < 1.0


def test_mcnemar_exact_is_exact_past_a_float_power_of_two():
    import math

    from torchrl_sherpa.metrics import mcnemar_exact

    # small counts: the binomial tail written out
    assert mcnemar_exact(3, 0) == pytest.approx(2 * 1 / 8)
    assert mcnemar_exact(2, 5) == mcnemar_exact(5, 2) == pytest.approx(2 * (1 + 7 + 21) / 128)
    # more than 1,023 discordant episodes (2.0**n overflowed a float): the tail is exact, and the
    # normal approximation agrees at this size
    n, k = 1100, 500
    z = (k + 0.5 - n / 2) / math.sqrt(n / 4)
    assert mcnemar_exact(600, 500) == pytest.approx(0.0028195, rel=1e-4)
    assert mcnemar_exact(k, n - k) == pytest.approx(math.erfc(-z / math.sqrt(2)), rel=0.02)
    assert mcnemar_exact(520, 510) == pytest.approx(0.7792, abs=1e-4) and mcnemar_exact(5000, 0) == 0.0
