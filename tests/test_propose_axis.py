"""The axis a clicked contour turns about, proposed from the part (`scenes.axis.propose_axis`)."""

from __future__ import annotations

import io

import numpy as np
import pytest
import trimesh

from scenes.axis import curvature_directions, edge_axis, propose_axis
from scenes.collision import convex_piece
from scenes.workpiece import Workpiece
from scenes.workpieces import build_workpiece


def _click(wp: Workpiece, k: int = 3) -> tuple[np.ndarray, np.ndarray]:
    s = wp.seam
    assert s is not None
    i = k * len(s.points_m) // 7
    return s.points_m[i], s.normals[i]


def _turned(wp: Workpiece, R: np.ndarray) -> Workpiece:
    mesh = trimesh.Trimesh(wp.mesh.vertices @ R.T, wp.mesh.faces, process=False)
    return Workpiece(f"{wp.name}_turned", mesh, (convex_piece(mesh.vertices),), 0.0, None)


def test_a_disc_standing_up_turns_about_z() -> None:
    wp = build_workpiece("disc")
    got = propose_axis(wp, *_click(wp))
    assert got.source == "extrusion"
    assert got.axis.tolist() == [0.0, 0.0, 1.0]  # exactly: a standing part's task is unchanged


def test_the_same_disc_lying_on_its_side_turns_about_y() -> None:
    wp = build_workpiece("disc_on_side")
    assert wp.mesh.bounds[0, 2] == pytest.approx(0.0)  # resting on its rim
    got = propose_axis(wp, *_click(wp))
    assert got.source == "extrusion"
    assert got.axis.tolist() == [0.0, 1.0, 0.0]
    s = wp.seam
    assert s is not None
    assert np.abs(s.normals @ got.axis).max() < 1e-9  # the rim's normals are square to it


def test_an_elliptical_extrusion_turned_90_deg_turns_about_its_new_axis() -> None:
    c, s = 0.0, 1.0  # 90° about y: its z becomes x
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    wp = _turned(build_workpiece("ellipse", seed=3), R)
    base = build_workpiece("ellipse", seed=3)
    p, n = _click(base)
    got = propose_axis(wp, R @ p, R @ n)
    assert got.source == "extrusion"
    assert got.axis.tolist() == [1.0, 0.0, 0.0]


def test_a_mesh_of_a_ring_on_its_side_from_an_stl_turns_about_its_principal_direction() -> None:
    """No extrusion (a collar), no seam (an imported mesh): the face's principal curvature."""
    ring = build_workpiece("ring_on_side")
    data = ring.mesh.export(file_type="stl")
    mesh = trimesh.load(io.BytesIO(data), file_type="stl", force="mesh")
    wp = Workpiece("ring_stl", mesh, (convex_piece(mesh.vertices),), 0.0, None)
    for k in (1, 3, 5):
        p, n = _click(ring, k)
        got = propose_axis(wp, p, n)
        assert got.source == "curvature"
        assert abs(float(got.axis @ [0.0, 1.0, 0.0])) > np.cos(np.radians(2.0)), got.axis
        _least, most = curvature_directions(wp, p, n)  # type: ignore[misc]
        t = ring.seam.tangents[k * len(ring.seam.points_m) // 7]  # type: ignore[union-attr]
        assert abs(float(most @ t)) > np.cos(np.radians(10.0))  # the contour runs along it


def test_the_clicked_edge_is_the_nearest_feature_edge() -> None:
    wp = build_workpiece("disc_on_side")
    p, _ = _click(wp)
    e = edge_axis(wp, p + np.array([0.0, 0.015, 0.0]))  # at the rim's edge on the +y face
    assert e is not None and abs(float(e @ [0.0, 1.0, 0.0])) < 1e-9  # along the rim, not across


def test_a_drafted_wall_turns_about_the_part_axis_not_its_slanted_generator() -> None:
    """A frustum (18° draft) from an STL: the normals keep their component along z, so z is the
    axis (the direction of least curvature would be the generator, 18° off)."""
    mesh = trimesh.creation.revolve(np.array([[0, 0], [60, 0], [40, 60], [0, 60.0]]), sections=128)
    mesh.apply_scale(0.001)
    wp = Workpiece("frustum", mesh, (convex_piece(mesh.vertices),), 0.0, None)
    phi = np.arctan2(20.0, 60.0)
    got = propose_axis(wp, np.array([-0.05, 0.0, 0.03]), np.array([-np.cos(phi), 0.0, np.sin(phi)]))
    assert got.source == "curvature"
    assert got.axis.tolist() == [0.0, 0.0, 1.0]  # snapped: the standing part's task as before


def test_a_box_clicked_on_a_side_turns_about_z_and_on_its_top_about_another_axis() -> None:
    box = trimesh.creation.box(extents=(0.12, 0.08, 0.03))
    wp = Workpiece("box", box, (box,), 0.0, None)
    side = propose_axis(wp, np.array([-0.06, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]))
    assert side.source == "extrusion" and side.axis.tolist() == [0.0, 0.0, 1.0]
    top = propose_axis(wp, np.array([0.0, 0.0, 0.015]), np.array([0.0, 0.0, 1.0]))
    assert top.source == "extrusion" and abs(float(top.axis[2])) < 1e-12
