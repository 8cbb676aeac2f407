import numpy as np

from compasscal.quality import figures as quality
from compasscal.simulation import field_ned
from compasscal.geometry.rotations import R_body_to_ned_from_euler, random_rotation, rot_z


def test_cells_are_nearly_equal_area(rng):
    d = rng.normal(size=(400_000, 3))
    counts = quality.cell_counts(d)
    share = counts / counts.sum()
    assert counts.size == quality.COVERAGE_CELLS
    # Fibonacci cells are within ~10 % of 1/100 of the sphere each (random error here ~1.6 %)
    assert share.min() > 0.0088 and share.max() < 0.0112


def test_full_sphere_covered_and_hemisphere_gap_named(rng):
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    full = quality.coverage(d)
    assert full.field_fraction == 1.0 and full.missing_field_regions == []
    upper = d[d[:, 2] < 0.2]  # nothing with the field along +z
    cov = quality.coverage(upper)
    assert 0.6 < cov.field_fraction < 0.75  # 60 % of the area, plus the cells the cut passes through
    assert cov.missing_field_regions[0] == "+z"


def test_missing_attitudes_named_from_gravity(rng):
    R = random_rotation(rng, 5000)
    accel = np.einsum("nji,j->ni", R, [0.0, 0.0, -9.81])
    nose_down = -accel[:, 0] / 9.81 > 0.5  # gravity along body +x: nose pointing down
    cov = quality.coverage(rng.normal(size=(int((~nose_down).sum()), 3)), accel[~nose_down])
    assert cov.missing_attitudes == ["nose down"]


def heading_from(b_cal, R):
    """Tilt-compensated heading (rad) from calibrated body field and the true attitude."""
    R_level = np.einsum("nji,njk->nik", rot_z(np.arctan2(R[:, 1, 0], R[:, 0, 0])), R)
    h = np.einsum("nij,nj->ni", R_level, b_cal)
    return np.arctan2(-h[:, 1], h[:, 0])


def test_heading_gradient_matches_finite_differences(rng):
    W = np.eye(3) + 0.05 * rng.normal(size=(3, 3))
    o = rng.normal(size=3) * 20
    F, dip = 50.0, 60.0
    grad = quality.heading_error_gradient(W, F, dip, tilt_deg=30.0, n_yaw=12, n_tilt_dir=4)
    # rebuild the same attitudes
    yaw = np.radians(np.arange(12) * 30.0)
    a = np.arange(4) * np.pi / 2
    Y, P = np.meshgrid(yaw, np.radians(30) * np.cos(a), indexing="ij")
    _, Rr = np.meshgrid(yaw, np.radians(30) * np.sin(a), indexing="ij")
    R = R_body_to_ned_from_euler(Y.ravel(), P.ravel(), Rr.ravel())
    b = np.einsum("nji,j->ni", R, field_ned(F, dip))
    m = np.linalg.solve(W, b.T).T + o
    eps = 1e-6
    for k in range(12):
        dp = np.zeros(12)
        dp[k] = eps
        o2, W2 = o + dp[:3], W + dp[3:].reshape(3, 3)
        diff = heading_from((m - o2) @ W2.T, R) - heading_from((m - o) @ W.T, R)
        dpsi = np.angle(np.exp(1j * diff)) / eps  # wrapped: headings near 180 deg jump by 2 pi
        np.testing.assert_allclose(grad[:, k], dpsi, rtol=1e-4, atol=1e-8)


def test_predicted_heading_error_scales_with_covariance():
    W, o = np.eye(3), np.zeros(3)
    cov = np.zeros((12, 12))
    cov[:3, :3] = np.eye(3) * 0.1 ** 2  # 0.1 uT offset std per axis
    pred = quality.predicted_heading_error_deg(W, cov, 50.0, 60.0)
    # level: heading error = offset error across the horizontal field / H, H = 25 uT
    assert abs(pred["level"] - np.degrees(0.1 / 25.0)) < 1e-9
    pred4 = quality.predicted_heading_error_deg(W, 4 * cov, 50.0, 60.0)
    assert abs(pred4["tilt30"] - 2 * pred["tilt30"]) < 1e-12
    assert quality.predicted_heading_error_deg(W, None, 50.0)["level"] is None


def test_matrix_condition_flags_negated_and_collapsed():
    assert quality.matrix_condition(-np.eye(3))["determinant_sign"] == -1
    c = quality.matrix_condition(np.diag([1.0, 1.0, 1e-9]))
    assert c["condition_number"] > 1e8


def test_coverage_from_a_representative_sample_decides_as_every_row_does():
    # a long recording's coverage looks at its sample first and at the other rows only near the cells the sample
    # leaves empty (issue 23): the same cells covered, the same gravity figures and tilt as from every row, also
    # where only rows outside the sample reach a cap, some accelerometer rows are missing and some are not static
    from compasscal.pipeline.represent import representative_rows

    rng = np.random.default_rng(12)
    n = 200_000
    field = rng.normal(size=(n, 3))
    down = rng.normal(size=(n, 3))
    sample = representative_rows(n, samples=20_000, block=100, above=0)
    for v in (field, down):   # the sample never points into the +z cap; the other rows do
        cap = v[sample, 2] > 0.8 * np.linalg.norm(v[sample], axis=1)
        v[sample[cap], 2] *= -1.0
    accel = -9.8 * down / np.linalg.norm(down, axis=1, keepdims=True)
    accel[::997] = np.nan
    static = rng.random(n) < 0.9
    every, sampled = quality.coverage(field, accel, static), quality.coverage(field, accel, static, sample)
    assert sampled.field_fraction == every.field_fraction and sampled.gravity_fraction == every.gravity_fraction
    assert sampled.missing_field_regions == every.missing_field_regions
    assert sampled.missing_attitudes == every.missing_attitudes
    assert sampled.max_tilt_deg == every.max_tilt_deg
    # the cells the sample left empty hold exactly the counts of every row
    empty = quality.cell_counts(field[sample]) == 0
    assert empty.any() and np.array_equal(sampled.field_counts[empty], every.field_counts[empty])


def test_sampled_cell_counts_makes_the_other_rows_only_where_the_sample_leaves_a_cell_empty():
    # a long recording's calibrated field is made for the sample's rows first (issue 23): the same counts as
    # cell_counts(field, sample) from every row's field, and the other rows are asked for only when a cell is empty
    from compasscal.pipeline.represent import representative_rows

    rng = np.random.default_rng(13)
    n = 200_000
    field = rng.normal(size=(n, 3))
    sample = representative_rows(n, samples=20_000, block=100, above=0)
    asked: list[int] = []

    def directions_of(rows):
        asked.append(int(np.count_nonzero(rows)) if rows.dtype == bool else len(rows))
        return field[rows]

    assert np.array_equal(quality.sampled_cell_counts(n, sample, directions_of), quality.cell_counts(field, sample))
    assert asked == [len(sample)]                        # every cell covered by the sample: no other row made
    cap = field[sample, 2] > 0.8 * np.linalg.norm(field[sample], axis=1)
    field[sample[cap], 2] *= -1.0                         # the sample never points into the +z cap; the others do
    asked.clear()
    counts = quality.sampled_cell_counts(n, sample, directions_of)
    assert np.array_equal(counts, quality.cell_counts(field, sample)) and asked == [len(sample), n - len(sample)]
    empty = quality.cell_counts(field[sample]) == 0
    assert empty.any() and np.array_equal(counts[empty], quality.cell_counts(field)[empty])


def test_sampled_cell_counts_with_many_cells_empty_assign_every_other_row_alike(monkeypatch):
    # from _PREFILTER_MAX_EMPTY empty cells on the other rows are assigned without picking the near ones first (most
    # rows are near, issue 23): the same counts as with the pick
    from compasscal.pipeline.represent import representative_rows

    rng = np.random.default_rng(21)
    n = 200_000
    field = rng.normal(size=(n, 3))
    sample = representative_rows(n, samples=20_000, block=100, above=0)
    field[sample, 2] = -np.abs(field[sample, 2])          # the sample sees one hemisphere only: ~half the cells empty
    empty = quality.cell_counts(field[sample]) == 0
    assert empty.sum() >= quality._PREFILTER_MAX_EMPTY
    direct = quality.sampled_cell_counts(n, sample, field.__getitem__)
    monkeypatch.setattr(quality, "_PREFILTER_MAX_EMPTY", quality.COVERAGE_CELLS + 1)
    picked = quality.sampled_cell_counts(n, sample, field.__getitem__)
    assert np.array_equal(direct, picked)
    assert np.array_equal(direct[empty], quality.cell_counts(field)[empty])


def test_cell_index_is_the_nearest_centre_across_chunks_and_skips_bad_rows(rng):
    # every direction's nearest cell centre (float64, away from ties at float32 resolution), over several chunks,
    # with and without rows that have no direction (NaN, zero): those get -1 and shift no other row
    d = rng.normal(size=(3 * quality._CHUNK + 123, 3)) * [1.0, 2.0, 0.5]
    dots = (d / np.linalg.norm(d, axis=1)[:, None]) @ quality._CELLS.T
    best = np.argmax(dots, axis=1)
    top2 = np.sort(dots, axis=1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-5
    assert clear.mean() > 0.99
    idx = quality.cell_index(d)
    np.testing.assert_array_equal(idx[clear], best[clear])
    bad = d.copy()
    bad[::11] = np.nan
    bad[7] = 0.0
    with_bad = quality.cell_index(bad)
    dropped = np.zeros(len(d), dtype=bool)
    dropped[::11] = dropped[7] = True
    assert np.all(with_bad[dropped] == -1)
    np.testing.assert_array_equal(with_bad[~dropped], idx[~dropped])
