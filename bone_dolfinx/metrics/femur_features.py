"""The lecture's features of the 2-D proximal femur, each as its own test on the cell densities, and the
similarity of two density maps (issue 25, item 2). Numpy and mpi4py only; every number is a sum over the
owned cells reduced over the ranks, so it is the same on any number of ranks.

The rules were fixed before the runs they judge (the thresholds below, in g/cm³; the geometry from
bone_dolfinx.metrics.femur_regions, i.e. from the femur2d parameters):

- ``compressive_band``: the principal compressive band is *denser than its surroundings and connected from
  the superior head to the calcar* when, at each of STATIONS equal stations along the band's axis (from its
  head end to its calcar end), the band's mean exceeds the mean of its flanks — the strips of the band's
  width on either side — by more than TOL; the calcar's and the lateral cortex's cells are left out
  of both (cortical bone, not the band or its trabecular surroundings). One station below is a break:
  the band is not connected.
- ``cortical_shaft``: the shaft is *a dense cortex around a low-density canal* when, at each of STATIONS
  stations from the medial contour's corner K (where the calcar meets the shaft) down to the regions' lower
  end, both cortices (the strips of the regions' cortex thickness t inside the medial and lateral shaft
  edges) exceed the canal between them by more than TOL.
- ``wards_below_bands``: Ward's triangle's mean is below the principal compressive band's by more than TOL.
  The lecture's secondary arcuate system (medial joint surface to the lateral metaphysis) has no region
  here and no test: its path is not fixed by anything this code could cite.

``map_similarity``: two density maps on the same cells (the runs of one demo share their mesh), the
area-weighted Pearson correlation r and the relative L2 difference ‖ρ_a − ρ_b‖ / ‖ρ_b‖.
"""

import numpy as np

from bone_dolfinx.metrics.cells import allsum
from bone_dolfinx.metrics.femur_regions import RATIOS, _parameters, femur_regions, medial_contour

__all__ = ["STATIONS", "TOL", "compressive_band", "cortical_shaft", "wards_below_bands", "map_similarity",
           "band_frame"]

STATIONS = 8
TOL = 0.02  # g/cm³: the demo's MARGIN (2 % of ρ0)


def band_frame(regions=None):
    """(start, axis u, across n, length, width) of the principal compressive band: start the midpoint of its
    head end, u the unit vector along it towards the calcar, n across it."""
    regions = regions or femur_regions()
    v = regions["principal_compressive"].vertices  # head-lateral, far-lateral, far-medial, head-medial
    start, end = (v[0] + v[3]) / 2, (v[1] + v[2]) / 2
    u = (end - start) / np.linalg.norm(end - start)
    n = np.array([-u[1], u[0]])
    return start, u, n, float(np.linalg.norm(end - start)), float(np.linalg.norm(v[3] - v[0]))


def _station_means(comm, masks, station, areas, rho, k):
    """[[Σ A ρ, Σ A] per mask] per station, over the ranks: (k, len(masks), 2)."""
    parts = np.zeros((k, len(masks), 2))
    for i in range(k):
        at = station == i
        for j, m in enumerate(masks):
            sel = at & m
            parts[i, j] = np.sum(areas[sel] * rho[sel]), np.sum(areas[sel])
    return allsum(comm, parts)


def _means(sums):
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(sums[..., 1] > 0, sums[..., 0] / np.where(sums[..., 1] > 0, sums[..., 1], 1), np.nan)


def compressive_band(comm, centroids, areas, rho, regions=None, stations=STATIONS, tol=TOL) -> dict:
    """The band against its flanks at each station (module docstring; collective)."""
    regions = regions or femur_regions()
    start, u, n, length, w = band_frame(regions)
    d = np.asarray(centroids, dtype=float)[:, :2] - start
    s, q = d @ u, d @ n
    station = np.floor(s / length * stations).astype(int)
    station[(s < 0) | (s >= length)] = -1
    cortical = regions["calcar"].contains(centroids) | regions["lateral_cortex"].contains(centroids)
    band = (np.abs(q) <= w / 2) & ~cortical
    flank = (np.abs(q) > w / 2) & (np.abs(q) <= 3 * w / 2) & ~cortical
    means = _means(_station_means(comm, [band, flank], station, areas, rho, stations))
    excess = means[:, 0] - means[:, 1]
    ok = bool(np.all(np.isfinite(excess)) and np.all(excess > tol))
    return {"band": means[:, 0].tolist(), "flanks": means[:, 1].tolist(), "excess": excess.tolist(),
            "stations_above": int(np.sum(excess > tol)), "stations": stations, "connected": ok}


def cortical_shaft(comm, centroids, areas, rho, p=None, stations=STATIONS, tol=TOL) -> dict:
    """Both cortices against the canal at each station down the shaft (module docstring; collective)."""
    p = _parameters(p)
    t = RATIOS["cortex"] * p["shaft_width"]
    _, _, K, B = medial_contour(p)
    x_med, x_lat = p["offset"] - p["shaft_width"] / 2, p["offset"] + p["shaft_width"] / 2
    c = np.asarray(centroids, dtype=float)
    x, y = c[:, 0], c[:, 1]
    top, bottom = K[1], B[1]
    station = np.floor((top - y) / (top - bottom) * stations).astype(int)
    station[(y > top) | (y <= bottom)] = -1
    medial = (x >= x_med) & (x < x_med + t)
    lateral = (x > x_lat - t) & (x <= x_lat)
    canal = (x >= x_med + t) & (x <= x_lat - t)
    means = _means(_station_means(comm, [medial, canal, lateral], station, areas, rho, stations))
    low = np.minimum(means[:, 0], means[:, 2]) - means[:, 1]
    ok = bool(np.all(np.isfinite(low)) and np.all(low > tol))
    return {"medial": means[:, 0].tolist(), "canal": means[:, 1].tolist(), "lateral": means[:, 2].tolist(),
            "cortex_minus_canal": low.tolist(), "stations_above": int(np.sum(low > tol)),
            "stations": stations, "dense_cortex_around_canal": ok}


def wards_below_bands(region_means: dict, tol=TOL) -> dict:
    """Ward's triangle below the principal compressive band by more than tol (region_means: {name: mean})."""
    by = region_means["principal_compressive"] - region_means["wards_triangle"]
    return {"principal_minus_wards": by, "below": bool(by > tol), "arcuate": "not tested (no region)"}


def map_similarity(comm, areas, a, b) -> dict:
    """Area-weighted Pearson r and ‖a − b‖/‖b‖ of two cell-density maps on the same cells (collective)."""
    w, a, b = (np.asarray(v, dtype=float) for v in (areas, a, b))
    s = allsum(comm, [w.sum(), (w * a).sum(), (w * b).sum()])
    ma, mb = s[1] / s[0], s[2] / s[0]
    m = allsum(comm, [(w * (a - ma) * (b - mb)).sum(), (w * (a - ma) ** 2).sum(), (w * (b - mb) ** 2).sum(),
                      (w * (a - b) ** 2).sum(), (w * b * b).sum()])
    r = m[0] / np.sqrt(m[1] * m[2]) if m[1] > 0 and m[2] > 0 else float("nan")
    return {"pearson_r": float(r), "relative_l2": float(np.sqrt(m[3] / m[4]))}
