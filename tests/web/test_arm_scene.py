"""The viser scene: the arm follows q, cylinders slide, targets show and turn green, the map.

A stand-in runtime returns snapshots whose q and game the test sets; the scene is built
with its update thread off and driven frame by frame with ``update_once``, and the test
reads viser's Python-side handles. One test also connects a websocket client.
"""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st

from control.laws import kinematics
from control.laws.position import RBF_CENTRES_M
from control.params import geometry as geo
from control.runtime.api import LoopStats, Mode, Snapshot
from web.scene import (
    CYLINDER_KEYS,
    ArmScene,
    cylinder_pose,
    diverging_rgb,
    learned_force_field,
    quat_z_to,
)

_Q_A = np.array([0.0, 0.0, 0.0, 0.0])
_Q_B = np.array([0.3, -0.2, 0.2, 0.1])


class FakeRuntime:
    """The facade's reading side: snapshot() and export_learned() with settable values."""

    def __init__(self) -> None:
        self.q = _Q_A.copy()
        self.x_hat = np.array([0.05, 0.40, -0.20, 0.0])
        self.game: dict | None = None
        self.a_hat: np.ndarray | None = None
        self.t_s = 0.0
        self.tick = 0
        self.snapshots = 0

    def snapshot(self) -> Snapshot:
        self.snapshots += 1
        self.tick += 1
        z4, z8 = np.zeros(4), np.zeros(8)
        return Snapshot(
            t_s=self.t_s,
            tick=self.tick,
            mode=Mode.ACTIVE,
            task="reach_game",
            x_hat=self.x_hat.copy(),
            xd_hat=z4,
            x_des=z4,
            q=self.q.copy(),
            F_des=z4,
            f_des=z4,
            f_meas=z4,
            p_chamber_pa=z8,
            u_spool_v=z8,
            leak_hat_kg_s=z8,
            supervisor="ok",
            loop=LoopStats(self.tick, 0.001, 0.0, 0.0, 0.0, 0, 0.0),
            game=None if self.game is None else dict(self.game),
        )

    def export_learned(self) -> dict:
        return {} if self.a_hat is None else {"version": 1, "a_hat": self.a_hat.copy()}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def scene_and_runtime():
    runtime = FakeRuntime()
    scene = ArmScene(runtime, port=_free_port(), map_poll_s=0.5)
    scene.start(thread=False)
    yield scene, runtime
    scene.stop()


def _rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, x, y, z = wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return R @ v


def _ends(handle) -> tuple[np.ndarray, np.ndarray]:
    """The two end centres of a viser cylinder (axis along local z, centred)."""
    half = _rotate(np.asarray(handle.wxyz), np.array([0.0, 0.0, 0.5 * handle.height]))
    p = np.asarray(handle.position)
    return p - half, p + half


def test_hand_and_joints_follow_q(scene_and_runtime) -> None:
    scene, rt = scene_and_runtime
    g = geo.DEFAULT_ARM.packed()
    rt.q = _Q_A.copy()
    scene.update_once()
    hand_a = np.array(scene.handles["hand"].position)
    elbow_a = np.array(scene.handles["joint_q4"].position)
    rt.q = _Q_B.copy()
    scene.update_once()
    hand_b = np.array(scene.handles["hand"].position)
    # The hand sits at the forward kinematics' hand point (eq. 30) for each q.
    np.testing.assert_allclose(hand_a, kinematics.forward_kinematics(_Q_A, g)[:3], atol=1e-6)
    np.testing.assert_allclose(hand_b, kinematics.forward_kinematics(_Q_B, g)[:3], atol=1e-6)
    assert np.linalg.norm(hand_b - hand_a) > 0.05
    assert np.linalg.norm(np.array(scene.handles["joint_q4"].position) - elbow_a) > 0.01
    # Joint 1 sits on the ground: it must not move.
    np.testing.assert_allclose(scene.handles["joint_q1"].position, g[0], atol=1e-9)
    # The link polyline ends at the hand.
    links = np.asarray(scene.handles["links"].points)
    np.testing.assert_allclose(links[-1, 1], hand_b, atol=1e-5)


def test_cylinders_span_base_to_rod_and_slide(scene_and_runtime) -> None:
    scene, rt = scene_and_runtime
    g = geo.DEFAULT_ARM.packed()
    heights = {}
    for q in (_Q_A, _Q_B):
        rt.q = q.copy()
        scene.update_once()
        pts = kinematics.scene_points(q, g)
        lengths = kinematics.cylinder_lengths(q, g)
        for k, (b, r) in enumerate(CYLINDER_KEYS):
            barrel = scene.handles[f"barrel_{k}"]
            rod = scene.handles[f"rod_{k}"]
            b0, _ = _ends(barrel)
            _, r1 = _ends(rod)
            # Barrel starts at the base pivot, rod ends at the rod pivot.
            np.testing.assert_allclose(b0, pts[b], atol=1e-6)
            np.testing.assert_allclose(r1, pts[r], atol=1e-6)
            # Barrel plus the exposed rod make the cylinder's pivot length l_k.
            _, b1 = _ends(barrel)
            r0, _ = _ends(rod)
            exposed = np.linalg.norm(r1 - b1)
            assert barrel.height + exposed == pytest.approx(lengths[k], abs=1e-6)
            assert np.linalg.norm(r0 - pts[b]) < barrel.height  # rod starts inside
            heights[(k, tuple(q))] = (barrel.height, rod.height)
    for k in range(4):
        (ba, ra), (bb, rb) = heights[(k, tuple(_Q_A))], heights[(k, tuple(_Q_B))]
        la = kinematics.cylinder_lengths(_Q_A, g)[k]
        lb = kinematics.cylinder_lengths(_Q_B, g)[k]
        assert ba == pytest.approx(bb)  # the barrel keeps its length
        assert rb - ra == pytest.approx(lb - la, abs=1e-6)  # the rod takes the change
    assert any(
        abs(kinematics.cylinder_lengths(_Q_B, g)[k] - kinematics.cylinder_lengths(_Q_A, g)[k])
        > 0.01
        for k in range(4)
    )


def test_patient_geometry_changes_the_arm(scene_and_runtime) -> None:
    scene, rt = scene_and_runtime
    rt.q = _Q_A.copy()
    scene.update_once()
    y_default = scene.handles["hand"].position[1]
    scene.set_geometry(ua_m=geo.UA_DEFAULT_M + 0.05, v_m=geo.V_DEFAULT_M)
    scene.update_once()
    # At home the upper arm runs along +y (Appendix B): a longer arm puts the hand
    # 5 cm further forward.
    assert scene.handles["hand"].position[1] - y_default == pytest.approx(0.05, abs=1e-6)
    scene.set_geometry(ua_m=geo.UA_DEFAULT_M, v_m=geo.V_DEFAULT_M)
    scene.update_once()


def test_targets_appear_and_are_marked_reached(scene_and_runtime) -> None:
    scene, rt = scene_and_runtime
    h = scene.handles
    rt.game = None
    rt.t_s = 10.0
    scene.update_once()
    assert not h["target"].visible and not h["cursor"].visible
    target = [0.12, 0.45, -0.15]
    rt.game = {"target_m": target, "score": 0, "reached": 0, "shown": 1, "time_left_s": 50}
    scene.update_once()
    assert h["target"].visible and h["cursor"].visible
    np.testing.assert_allclose(h["target"].position, target)
    np.testing.assert_allclose(h["cursor"].position, rt.x_hat[:3])
    orange = tuple(h["target"].color)
    assert not h["feedback"].visible
    assert "reached 0 of 1" in h["score"].text and "50 s left" in h["score"].text
    # The patient reaches it: green, a message, the count goes up.
    rt.t_s = 11.0
    rt.game = {"target_m": target, "score": 10, "reached": 1, "shown": 1, "time_left_s": 49}
    scene.update_once()
    assert tuple(h["target"].color) != orange
    assert h["target"].color[1] > h["target"].color[0]  # green dominates
    assert h["feedback"].visible
    assert "Score 10" in h["score"].text and "reached 1 of 1" in h["score"].text
    assert h["reached"].visible
    np.testing.assert_allclose(h["reached"].position, target)
    # The next target: after the flash, orange again at the new place.
    rt.t_s = 13.0
    nxt = [-0.1, 0.5, -0.2]
    rt.game = {"target_m": nxt, "score": 10, "reached": 1, "shown": 2, "time_left_s": 47}
    scene.update_once()
    assert tuple(h["target"].color) == orange and not h["feedback"].visible
    assert not h["reached"].visible
    np.testing.assert_allclose(h["target"].position, nxt)
    # Reached and replaced in one snapshot (as a running game reports it): the green
    # mark stays where the reached target was, the new one is orange.
    rt.t_s = 14.0
    third = [0.0, 0.55, -0.1]
    rt.game = {"target_m": third, "score": 20, "reached": 2, "shown": 3, "time_left_s": 46}
    scene.update_once()
    assert h["reached"].visible and h["feedback"].visible
    np.testing.assert_allclose(h["reached"].position, nxt)
    np.testing.assert_allclose(h["target"].position, third)
    assert tuple(h["target"].color) == orange
    rt.game = None
    scene.update_once()
    assert not h["target"].visible and not h["reached"].visible


def test_impairment_map_from_learned_weights(scene_and_runtime) -> None:
    scene, rt = scene_and_runtime
    mu = RBF_CENTRES_M
    N = mu.shape[0]
    n0 = 60
    a_hat = np.zeros(3 * N)
    a_hat[2 * N + n0] = 10.0  # one z weight: a bump of lift around centre n0
    rt.a_hat = a_hat
    rt.t_s = 100.0
    v0 = scene.map_version
    scene.update_once()
    assert scene.map_version == v0 + 1
    arrows = np.asarray(scene.handles["map"].points)
    assert arrows.shape == (N, 2, 3)
    np.testing.assert_allclose(arrows[:, 0], mu, atol=1e-6)
    d = arrows[:, 1] - arrows[:, 0]
    # Every arrow points up (only a z weight), the longest sits at centre n0.
    assert np.all(np.abs(d[:, :2]) < 1e-7)
    assert int(np.argmax(d[:, 2])) == n0
    # A neighbour 10 cm away gets exp(-0.1^2 / (2 sigma^2)) of it (eq. 28).
    nb = int(np.argmin(np.abs(np.linalg.norm(mu - mu[n0], axis=1) - 0.1)))
    ratio = math.exp(-(0.1**2) / (2 * geo.RBF_SIGMA_M**2))
    assert d[nb, 2] / d[n0, 2] == pytest.approx(ratio, rel=1e-5)
    # The same weights polled again do not redraw.
    rt.t_s = 101.0
    scene.update_once()
    assert scene.map_version == v0 + 1
    # A map from the API (set_impairment_map) is drawn at once.
    force = np.zeros((N, 3))
    force[:, 0] = -3.0
    scene.set_impairment_map(mu, force)
    scene.update_once()
    d = np.diff(np.asarray(scene.handles["map"].points), axis=1)[:, 0]
    assert scene.map_version == v0 + 2 and np.all(d[:, 0] < 0)


def test_learned_force_field_closed_form() -> None:
    rng = np.random.default_rng(7)
    mu = rng.uniform(-0.2, 0.2, size=(6, 3))
    sigma = 0.08
    a_hat = rng.normal(size=18)
    F = learned_force_field(a_hat, mu, sigma)
    for m in range(6):
        g = np.exp(-np.sum((mu - mu[m]) ** 2, axis=1) / (2 * sigma**2))
        expected = [g @ a_hat[k * 6 : (k + 1) * 6] for k in range(3)]
        np.testing.assert_allclose(F[m], expected, rtol=1e-12)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_quat_turns_z_onto_direction(d: list[float]) -> None:
    v = np.array(d)
    if np.linalg.norm(v) < 1e-12:  # documented: too short to have a direction
        np.testing.assert_allclose(quat_z_to(v), [1, 0, 0, 0])
        return
    q = quat_z_to(v)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    # Near -z, 1 + d_z loses the lateral part below ~1e-8 (float64): that bounds the error.
    np.testing.assert_allclose(_rotate(q, np.array([0, 0, 1.0])), v / np.linalg.norm(v), atol=2e-8)


def test_cylinder_pose_and_colours() -> None:
    c, wxyz, L = cylinder_pose(np.array([1.0, 0, 0]), np.array([1.0, 0, -2.0]))
    np.testing.assert_allclose(c, [1.0, 0, -1.0])
    assert L == pytest.approx(2.0)
    np.testing.assert_allclose(_rotate(wxyz, np.array([0, 0, 1.0])), [0, 0, -1.0], atol=1e-12)
    rgb = diverging_rgb(np.array([-1.0, 0.0, 1.0, 5.0]))
    assert tuple(rgb[1]) == (247, 247, 247)
    assert rgb[0, 2] > rgb[0, 0] and rgb[2, 0] > rgb[2, 2]  # blue low, red high
    assert tuple(rgb[3]) == tuple(rgb[2])  # clipped


def _decode_viser(raw: bytes) -> list[dict]:
    """viser's wire frame: two little-endian sizes, zstd-compressed msgpack, buffers."""
    import msgspec
    import zstandard

    size = int.from_bytes(raw[:8], "little")
    n = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + n], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


def test_a_browser_client_gets_the_scene_and_the_arm_moving() -> None:
    websockets = pytest.importorskip("websockets.sync.client")
    rt = FakeRuntime()
    scene = ArmScene(rt, port=_free_port(), rate_hz=60)
    scene.start()  # with its update thread, as in service
    try:
        assert scene.server.get_host() == "127.0.0.1"
        url = f"ws://127.0.0.1:{scene.port}"
        with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
            names = {m.get("name") for m in _decode_viser(ws.recv(timeout=10))}
            assert {"/arm/hand", "/arm/links", "/game/target", "/map/arrows"} <= names
            assert {f"/arm/cylinders/{k}/rod" for k in range(4)} <= names
            rt.q = _Q_B.copy()
            expected = kinematics.forward_kinematics(_Q_B, geo.DEFAULT_ARM.packed())[:3]
            seen = None
            deadline = time.monotonic() + 10
            while seen is None and time.monotonic() < deadline:
                for m in _decode_viser(ws.recv(timeout=10)):
                    if m.get("type") == "SetPositionMessage" and m.get("name") == "/arm/hand":
                        seen = np.asarray(m["position"])
            assert seen is not None
            np.testing.assert_allclose(seen, expected, atol=1e-6)
    finally:
        scene.stop()
    assert rt.snapshots > 1
