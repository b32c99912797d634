"""group_msd against a plain NumPy reference, and its independence of the work split."""
import numpy as np
import pytest

from hopperhet.analysis import flow
from hopperhet.analysis.msd import GROUPS, group_msd, lag_frames
from hopperhet.analysis.origins import build_origins, origin_frames


def sparse_case(seed, n_disks=37, n_frames=60, stride=2):
    """Disks in and out of A, segments that break, five random groups (bit 0 not always set)."""
    rng = np.random.default_rng(seed)
    ok = rng.random((n_frames, n_disks)) < 0.92
    ok[0] = False
    in_a = rng.random((n_frames, n_disks)) < 0.7
    ends = flow.segment_ends(ok)
    origins = build_origins(in_a, ends, rng.random((n_frames, n_disks, 2)), origin_frames(n_frames, stride))
    steps = rng.normal(size=(n_disks, n_frames, 2))
    groups = (rng.random((origins.n_items, len(GROUPS))) < 0.6).astype(np.int32) @ (1 << np.arange(len(GROUPS)))
    return steps, flow.segment_cumsum(steps, ok), origins, groups.astype(np.int32)


def reference(steps, origins, groups, lags, n_groups):
    """Definition by brute force: R summed from t0 step by step, mean per origin, then over origins."""
    msd = np.full((n_groups, len(lags)), np.nan)
    count = np.zeros((n_groups, len(lags)), np.int64)
    for g in range(n_groups):
        for q, m in enumerate(lags):
            per_origin = []
            for t in range(origins.n_t0):
                vals = []
                for k in range(origins.offsets[t], origins.offsets[t + 1]):
                    a, i = int(origins.frame[k]), int(origins.disk[k])
                    if a + m <= origins.end[k] and (groups[k] >> g) & 1:
                        r = steps[i, a + 1:a + m + 1].sum(axis=0)
                        vals.append(float(r @ r))
                if vals:
                    per_origin.append(np.mean(vals))
                    count[g, q] += len(vals)
            if per_origin:
                msd[g, q] = np.mean(per_origin)
    return msd, count


@pytest.mark.parametrize("seed", [1, 2])
def test_group_msd_matches_numpy_reference(seed):
    steps, cumulative, origins, groups = sparse_case(seed)
    lags = lag_frames(59, 10)
    for n_groups in (len(GROUPS), 1):
        msd, count = group_msd(cumulative, origins, groups, lags, n_groups=n_groups, tile=4)
        ref, ref_count = reference(steps, origins, groups, lags, n_groups)
        np.testing.assert_array_equal(count, ref_count)
        np.testing.assert_array_equal(np.isnan(msd), np.isnan(ref))
        np.testing.assert_allclose(msd, ref, rtol=1e-12, atol=0)
        assert count.sum() > 0


def test_group_msd_is_bitwise_independent_of_block_and_tile():
    _, cumulative, origins, groups = sparse_case(3, n_disks=70, n_frames=80, stride=1)
    lags = lag_frames(79, 20)
    base = group_msd(cumulative, origins, groups, lags)
    for block, tile in [(1, 1), (3, 4), (7, 5), (16, 64), (10**6, 1000)]:
        msd, count = group_msd(cumulative, origins, groups, lags, block=block, tile=tile)
        np.testing.assert_array_equal(msd, base[0])
        np.testing.assert_array_equal(count, base[1])
    # the one-group path (no bit tests when every item is in group 0) gives group 0 bitwise
    all_in = groups | 1
    five, five_count = group_msd(cumulative, origins, all_in, lags)
    one, one_count = group_msd(cumulative, origins, all_in, lags, n_groups=1, tile=3)
    np.testing.assert_array_equal(one[0], five[0])
    np.testing.assert_array_equal(one_count[0], five_count[0])


def test_group_msd_rejects_bad_lags_and_split():
    _, cumulative, origins, groups = sparse_case(4)
    for lags in ([0, 1], [2, 2], []):
        with pytest.raises(ValueError):
            group_msd(cumulative, origins, groups, np.array(lags, np.int32))
    with pytest.raises(ValueError):
        group_msd(cumulative, origins, groups, np.array([1, 2], np.int32), tile=0)
