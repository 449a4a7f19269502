"""The femur's feature tests and the map similarity (bone_dolfinx/metrics/femur_features.py) on constructed
cell fields, against what each rule must say: a band denser than its flanks at every station is connected and
one weak station breaks it; a dense cortex around a low canal passes and a uniform shaft does not; the
similarity of a map with itself, with an affine image of itself and with a closed-form difference. On a grid
of small square "cells" over the femur's frame (the rules need centroids and areas only), split between the
ranks: the numbers are global."""

from mpi4py import MPI

import numpy as np
import pytest

from bone_dolfinx.metrics import femur_features as ff
from bone_dolfinx.metrics.femur_regions import RATIOS, medial_contour

H = 0.5  # mm: the grid's spacing (cells of H × H)


def grid():
    """This rank's share of the cell centroids and areas of a 0.5 mm grid over the proximal femur's frame."""
    x, y = np.meshgrid(np.arange(-30, 75, H) + H / 2, np.arange(-210, 30, H) + H / 2)
    c = np.c_[x.ravel(), y.ravel()]
    comm = MPI.COMM_WORLD
    mine = c[comm.rank::comm.size]
    return mine, np.full(len(mine), H * H)


def band_field(c, weak_station=None):
    """1 everywhere, 1.5 in the band's strip (|q| ≤ w/2), except 1.01 at one station if asked."""
    start, u, n, length, w = ff.band_frame()
    d = c - start
    s, q = d @ u, d @ n
    rho = np.ones(len(c))
    rho[np.abs(q) <= w / 2] = 1.5
    if weak_station is not None:
        k = np.floor(s / length * ff.STATIONS)
        rho[(np.abs(q) <= w / 2) & (k == weak_station)] = 1.01
    return rho


@pytest.mark.mpi
def test_a_dense_band_is_connected_and_one_weak_station_breaks_it():
    comm = MPI.COMM_WORLD
    c, a = grid()
    whole = ff.compressive_band(comm, c, a, band_field(c))
    assert whole["connected"] and whole["stations_above"] == ff.STATIONS
    # the band's mean is 1.5 where no calcar cell is left out of it, the flanks 1 (strips of 1 everywhere)
    assert np.allclose(whole["flanks"], 1.0, atol=1e-12)
    assert np.allclose(whole["band"][:-1], 1.5, atol=1e-12)
    broken = ff.compressive_band(comm, c, a, band_field(c, weak_station=3))
    assert not broken["connected"] and broken["stations_above"] == ff.STATIONS - 1
    assert broken["excess"][3] == pytest.approx(0.01, abs=1e-12)  # 1.01 against 1: below TOL = 0.02
    assert not ff.compressive_band(comm, c, a, np.ones(len(c)))["connected"]


@pytest.mark.mpi
def test_a_dense_cortex_around_a_low_canal_and_a_uniform_shaft():
    from bone_dolfinx.geometry.femur2d import FEMUR2D as p

    comm = MPI.COMM_WORLD
    c, a = grid()
    t = RATIOS["cortex"] * p["shaft_width"]
    x_med, x_lat = p["offset"] - p["shaft_width"] / 2, p["offset"] + p["shaft_width"] / 2
    cortex = ((c[:, 0] >= x_med) & (c[:, 0] < x_med + t)) | ((c[:, 0] > x_lat - t) & (c[:, 0] <= x_lat))
    rho = np.where(cortex, 1.7, 0.4)
    out = ff.cortical_shaft(comm, c, a, rho)
    assert out["dense_cortex_around_canal"] and out["stations_above"] == ff.STATIONS
    assert np.allclose(out["cortex_minus_canal"], 1.3, atol=1e-12)
    flat = ff.cortical_shaft(comm, c, a, np.ones(len(c)))
    assert not flat["dense_cortex_around_canal"] and flat["stations_above"] == 0
    _, _, K, B = medial_contour()
    assert K[1] > B[1]  # the stations run down the shaft


def test_wards_below_the_band():
    assert ff.wards_below_bands({"principal_compressive": 0.95, "wards_triangle": 0.80})["below"]
    assert not ff.wards_below_bands({"principal_compressive": 0.81, "wards_triangle": 0.80})["below"]


@pytest.mark.mpi
def test_map_similarity_closed_forms():
    comm = MPI.COMM_WORLD
    c, a = grid()
    rho = 1.0 + 0.3 * np.sin(c[:, 0] / 7.0) * np.cos(c[:, 1] / 11.0)
    same = ff.map_similarity(comm, a, rho, rho)
    assert same["pearson_r"] == pytest.approx(1.0, abs=1e-14) and same["relative_l2"] == 0.0
    affine = ff.map_similarity(comm, a, 0.5 + 2.0 * rho, rho)
    assert affine["pearson_r"] == pytest.approx(1.0, abs=1e-12)
    flipped = ff.map_similarity(comm, a, 2.0 - rho, rho)
    assert flipped["pearson_r"] == pytest.approx(-1.0, abs=1e-12)
    # ‖1.1 ρ − ρ‖ / ‖ρ‖ = 0.1 exactly
    assert ff.map_similarity(comm, a, 1.1 * rho, rho)["relative_l2"] == pytest.approx(0.1, rel=1e-12)

