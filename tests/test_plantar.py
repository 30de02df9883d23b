"""Plantar results: the sensor grid conserves force; maps render."""

import numpy as np

from footfe.results.plantar import plot_plantar_map, sensor_grid, write_sensor_grid_csv


def test_sensor_grid_total_force_equals_contact_force_and_locates_peak(tmp_path):
    rng = np.random.default_rng(0)
    xy = rng.uniform([0, -40], [240, 50], (4000, 2))
    area = rng.uniform(2.0, 6.0, 4000)
    # a pressure bump under "MTH2" at (180, 0)
    p = 0.4 * np.exp(-((xy[:, 0] - 180) ** 2 + xy[:, 1] ** 2) / 200.0)
    grid, xe, ye = sensor_grid(xy, p * area, pitch=5.0)
    assert abs(grid.sum() * 25.0 - (p * area).sum()) <= 1e-10 * (p * area).sum()
    j, i = np.unravel_index(np.argmax(grid), grid.shape)
    assert abs(0.5 * (xe[i] + xe[i + 1]) - 180) <= 5 and abs(0.5 * (ye[j] + ye[j + 1])) <= 5
    write_sensor_grid_csv(tmp_path / "grid.csv", grid, xe, ye)
    lines = (tmp_path / "grid.csv").read_text().splitlines()
    assert lines[0].startswith("# footfe sensor grid: pitch_mm=5") and len(lines) == grid.shape[0] + 1
    plot_plantar_map(tmp_path / "map.png", xy, p * 1e3, {"MTH2": np.hypot(xy[:, 0] - 180, xy[:, 1]) < 15})
    assert (tmp_path / "map.png").stat().st_size > 10_000


def test_regional_sensor_peaks_read_what_a_platform_reads_not_a_rim_node():
    """Two regions 30 mm apart, uniform 0.3 and 0.1 MPa on 1 mm nodes (1 mm^2 each); region b also
    holds a rim node of 0.01 mm^2 at 5 MPa (0.05 N). Nodal peaks: 0.3 and 5 MPa. On 5 mm sensors
    the interior reads exactly the field (the cloud-in-cell weights of 1 mm nodes sum to one
    sensor's area), and the rim node adds at most its 0.05 N over 25 mm^2 to b's."""
    from footfe.results.plantar import regional_sensor_peaks

    g = np.arange(0.5, 30.0, 1.0)
    X, Y = np.meshgrid(g, g)
    a = np.column_stack([X.ravel(), Y.ravel()])
    b = a + [60.0, 0.0]
    xy = np.vstack([a, b, [[75.2, 14.9]]])
    area = np.r_[np.ones(2 * len(a)), 0.01]
    p = np.r_[np.full(len(a), 0.3), np.full(len(a), 0.1), 5.0]
    masks = {"a": np.r_[np.ones(len(a), bool), np.zeros(len(a) + 1, bool)],
             "b": np.r_[np.zeros(len(a), bool), np.ones(len(a) + 1, bool)], "c": np.zeros(len(xy), bool)}
    peaks = regional_sensor_peaks(xy, p * area, masks)
    assert abs(peaks["a"] - 0.3) <= 1e-12
    assert 0.1 <= peaks["b"] <= 0.1 + 0.05 / 25.0 + 1e-12 and p[masks["b"]].max() == 5.0
    assert peaks["c"] == 0.0


def test_a_node_wider_than_a_sensor_is_spread_over_its_area():
    """Nodes 8 mm apart (64 mm^2 each, the coarse foot's plantar skin is up to 80) under a uniform
    0.2 MPa: as points, the interior sensors read 0.08-0.41 MPa (a node near a sensor's centre
    puts most of its 12.8 N on its 25 mm^2); spread over their areas (4 x 4 points 2 mm apart),
    they read the field, and the total force is kept either way."""
    g = np.arange(4.0, 200.0, 8.0)
    X, Y = np.meshgrid(g, g)
    xy = np.column_stack([X.ravel(), Y.ravel()])
    area = np.full(len(xy), 64.0)
    force = 0.2 * area
    for spread, lo, hi in ((None, 0.4, 0.42), (area, 0.2 - 1e-9, 0.2 + 1e-9)):
        p, xe, ye = sensor_grid(xy, force, pitch=5.0, area=spread)
        assert abs(p.sum() * 25.0 - force.sum()) <= 1e-9 * force.sum()
        xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
        inner = p[np.ix_((yc > 30) & (yc < 170), (xc > 30) & (xc < 170))]
        assert lo <= inner.max() <= hi and (inner.min() < 0.1 if spread is None else inner.min() >= lo), (inner.min(), inner.max())
