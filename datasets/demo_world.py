"""The demo's simulated world: a mobile manipulator exploring two adjacent areas.

Everything is seeded and generated on the fly; nothing is downloaded.

Frames and units (metres, radians):

- ``world``: z up, the floor is ``z = 0``; the robot base starts at the world origin.
- ``base``: the mobile base, x forward, z up; its pose is planar, ``(x, y, yaw)`` in world.
- ``hand``: the arm's flange; ``T_base_hand`` from the arm.
- ``cam``: the camera on the hand (OpenCV axes: z forward, x right, y down);
  ``X = T_hand_cam`` is what hand/eye calibration recovers.

The scene: spheres (the objects) standing on a textured floor in two adjacent
areas A (``x < split``) and B (``x > split``), some of them in a shared strip
that view points of both areas see. The base visits a few view points in A,
drives a long detour (odometry drifts), then visits view points in B. At each
view point the arm holds the camera looking ahead and slightly down and moves
it sideways by a few millimetres per frame (the known motion that range from
image flow needs). People (moving squares) walk through the areas.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from calgraph.datasets.flow_synth import FlowScene, Plane, Sphere, render, textured_scene
from calgraph.datasets.handeye_arm import make_arm_session
from calgraph.datasets.registry import DatasetInfo, register
from calgraph.estimation.errors import InputError
from calgraph.estimation.geometry import invert_transform, planar_pose_matrix, relative_planar, transform_from_rt
from calgraph.estimation.handeye.data import HandEyeData, HandEyeSigmas

__all__ = [
    "DemoConfig",
    "DemoWorld",
    "ViewCapture",
    "make_demo_world",
    "capture_view",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DemoConfig:
    """Sizes and noise of the demo. ``small()`` is the reduced size the tests run."""

    seed: int = 0
    n_stations: int = 15
    split_x_m: float = 3.2
    objects_per_area: int = 3
    objects_shared: int = 5
    object_radius_m: float = 0.3
    object_spacing_m: float = 1.3  # objects on jittered grids: nodes this far apart ...
    object_jitter_m: float = 0.15  # ... each object moved up to this far per axis (>= 1.0 m apart)
    views_per_area: int = 6
    detour_steps: int = 40
    image_size: tuple[int, int] = (240, 180)  # (width, height) px
    focal_px: float = 225.0
    frames_per_view: int = 2
    step_m: float = 0.016  # sideways camera motion per frame
    image_noise: float = 0.003
    supersample: int = 2
    odom_sigma_xy_m: float = 0.01
    odom_sigma_yaw_rad: float = float(np.deg2rad(0.3))
    hand_sigmas: HandEyeSigmas = field(default_factory=lambda: HandEyeSigmas(cam_rot_rad=float(np.deg2rad(0.1))))
    n_people: int = 3
    robot_radius_m: float = 0.2
    robot_speed_mps: float = 1.0

    @classmethod
    def small(cls, seed: int = 0) -> DemoConfig:
        """A reduced demo: fewer arm stations and a shorter detour."""
        return cls(seed=seed, n_stations=10, detour_steps=12)


@dataclass(frozen=True)
class DemoWorld:
    """The simulated truth and the robot's measurements.

    Attributes
    ----------
    config
        The :class:`DemoConfig` it was made from.
    objects_center_m
        (n, 3) sphere centres in world; ``object_radius_m`` their radius.
    object_area
        (n,) 0 (A only), 1 (B only) or 2 (shared strip).
    split_x_m
        Border between the areas along world x.
    scene
        The renderable scene (floor plane + spheres, textured).
    handeye
        The calibration session on the simulated arm (truth ``X = T_hand_cam`` inside).
    T_base_hand_view
        (4, 4) hand pose used at every view point (camera ahead, tilted down).
    base_true
        (P, 3) true base poses ``(x, y, yaw)`` in world along the whole run.
    base_odom
        (P - 1, 3) measured odometry increments ``T_{k}_{k+1}`` as ``(x, y, yaw)``.
    odom_sigma
        (3,) 1-sigma of each odometry increment ``(x, y, yaw)``.
    views_a, views_b
        Indices into ``base_true`` of the view points in A and in B.
    K
        (3, 3) camera intrinsics; ``image_size`` (width, height).
    people
        List of ``(square (4, 2) vertices at t = 0, velocity (2,))``, metres and m/s.
    start_xy, goal_xy
        The planning query, world metres.
    walls
        List of (4, 2) rectangles: the long walls (the floor plan, known to the robot); the south wall
        has a door from each area into the corridor the base takes between them.
    """

    config: DemoConfig
    objects_center_m: FloatArray
    object_radius_m: float
    object_area: NDArray[np.int64]
    split_x_m: float
    scene: FlowScene
    handeye: HandEyeData
    T_base_hand_view: FloatArray
    base_true: FloatArray
    base_odom: FloatArray
    odom_sigma: FloatArray
    views_a: NDArray[np.int64]
    views_b: NDArray[np.int64]
    K: FloatArray
    image_size: tuple[int, int]
    people: list[tuple[FloatArray, FloatArray]]
    start_xy: FloatArray
    goal_xy: FloatArray
    walls: list[FloatArray]

    @property
    def X_true(self) -> FloatArray:
        assert self.handeye.truth is not None
        return self.handeye.truth.X

    def T_world_base_true(self, k: int) -> FloatArray:
        """(4, 4) true base pose k in world."""
        return planar_pose_matrix(self.base_true[k])

    def fov_deg(self) -> tuple[float, float]:
        """Full horizontal and vertical field of view, degrees."""
        w, h = self.image_size
        f = self.K[0, 0]
        return float(np.degrees(2 * np.arctan(w / 2 / f))), float(np.degrees(2 * np.arctan(h / 2 / f)))


@dataclass(frozen=True)
class ViewCapture:
    """What the robot records at one view point: frames and the hand's (measured) motion.

    ``frames`` (T, H, W); ``T_base_hand`` (T, 4, 4) the hand pose of each frame as the arm
    reports it (exact here: the arm's sideways steps are small and repeatable); ``range_true``
    (H, W) the true range of frame 0 (for evaluation only).
    """

    frames: FloatArray
    T_base_hand: FloatArray
    range_true: FloatArray


def _camera_view_pose(height_m: float, tilt_rad: float, forward_m: float) -> FloatArray:
    """``T_base_cam`` of a camera ``forward_m`` ahead of the base, looking along base x, tilted down."""
    z_c = np.array([np.cos(tilt_rad), 0.0, -np.sin(tilt_rad)])
    x_c = np.array([0.0, -1.0, 0.0])
    y_c = np.cross(z_c, x_c)
    return transform_from_rt(np.column_stack([x_c, y_c, z_c]), [forward_m, 0.0, height_m])


def _grid_layout(
    rng: np.random.Generator, x_span: tuple[float, float], y_span: tuple[float, float], n: int, cfg: DemoConfig
) -> FloatArray:
    """``n`` (x, y) object positions on a jittered grid over the rectangle ``x_span`` x ``y_span``.

    Grid nodes ``object_spacing_m`` apart (the grid shifted at random within the rectangle's
    slack), ``n`` of them drawn without replacement, each moved by up to ``object_jitter_m`` per
    axis: any two objects are at least ``spacing - 2 * jitter`` apart, whatever the seed.
    """
    sp, jit = cfg.object_spacing_m, cfg.object_jitter_m
    axes = []
    for lo, hi in (x_span, y_span):
        k = int(np.floor((hi - lo) / sp + 1e-9)) + 1
        shift = rng.uniform(0.0, (hi - lo) - (k - 1) * sp)
        axes.append(lo + shift + sp * np.arange(k))
    nodes = np.array([(x, y) for x in axes[0] for y in axes[1]])
    pick = rng.choice(len(nodes), size=n, replace=False)
    return nodes[np.sort(pick)] + rng.uniform(-jit, jit, size=(n, 2))


def _place_objects(rng: np.random.Generator, cfg: DemoConfig, split: float) -> tuple[FloatArray, NDArray[np.int64]]:
    """Objects of area A, of area B and of the shared strip, each set on its own jittered grid."""
    regions = [
        ((-2.6, -1.0), (0.6, 4.4), 0, cfg.objects_per_area),
        ((2 * split + 1.0, 2 * split + 2.6), (0.6, 4.4), 1, cfg.objects_per_area),
        ((split - 0.8, split + 0.8), (1.1, 3.9), 2, cfg.objects_shared),  # where both areas' views look
    ]
    centres: list[FloatArray] = []
    areas: list[int] = []
    for xs, ys, area, n in regions:
        xy = _grid_layout(rng, xs, ys, n, cfg)
        centres += [np.array([p[0], p[1], cfg.object_radius_m]) for p in xy]
        areas += [area] * n
    return np.array(centres), np.array(areas, dtype=np.int64)


def _check_layout(cfg: DemoConfig, split: float) -> None:
    """The layout promises what it can always place: enough grid nodes, objects apart (InputError otherwise)."""
    sp, jit, r = cfg.object_spacing_m, cfg.object_jitter_m, cfg.object_radius_m
    if not (sp >= 4 * r and 0 <= jit and sp - 2 * jit >= 3 * r):
        raise InputError(
            f"object_spacing_m must be >= 4 radii ({4 * r:.2f} m) and spacing - 2 * jitter >= 3 radii "
            f"({3 * r:.2f} m); got spacing {sp} m, jitter {jit} m",
            field="object_spacing_m",
        )
    for name, (x0, x1), (y0, y1), n in (
        ("objects_per_area", (-2.6, -1.0), (0.6, 4.4), cfg.objects_per_area),
        ("objects_shared", (split - 0.8, split + 0.8), (1.1, 3.9), cfg.objects_shared),
    ):
        room = (int(np.floor((x1 - x0) / sp + 1e-9)) + 1) * (int(np.floor((y1 - y0) / sp + 1e-9)) + 1)
        if not 0 <= n <= room:
            raise InputError(
                f"{name} must be 0..{room} (grid nodes {sp} m apart in a {x1 - x0:.1f} x {y1 - y0:.1f} m region), "
                f"got {n}",
                field=name,
            )


def _walls(split: float) -> list[FloatArray]:
    """The long walls: the north wall whole, the south wall with a door into the corridor from each area."""
    x_end = 2 * split + 3.0
    spans_south = [(-3.0, 0.4), (1.4, 2 * split - 0.5), (2 * split + 0.5, x_end)]
    walls = [np.array([[-3.0, 5.0], [x_end, 5.0], [x_end, 5.1], [-3.0, 5.1]])]
    walls += [np.array([[a, -0.1], [b, -0.1], [b, 0.0], [a, 0.0]]) for a, b in spans_south]
    return walls


def make_demo_world(cfg: DemoConfig | None = None) -> DemoWorld:
    """Build the seeded demo world (objects, arm session, base run, people)."""
    cfg = cfg or DemoConfig()
    rng = np.random.default_rng([cfg.seed, 8000])
    split = cfg.split_x_m
    _check_layout(cfg, split)
    centres, areas = _place_objects(rng, cfg, split)
    floor = Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    objects: tuple[Plane | Sphere, ...] = (
        floor,
        *(Sphere((float(c[0]), float(c[1]), float(c[2])), cfg.object_radius_m) for c in centres),
    )
    scene = textured_scene(objects, seed=cfg.seed)

    handeye = make_arm_session(n_stations=cfg.n_stations, sigmas=cfg.hand_sigmas, seed=cfg.seed)
    assert handeye.truth is not None
    T_base_cam_view = _camera_view_pose(height_m=0.9, tilt_rad=np.deg2rad(18.0), forward_m=0.25)
    T_base_hand_view = T_base_cam_view @ invert_transform(handeye.truth.X)

    # Base run: views in A looking east, a detour south and around, views in B looking west.
    # Each area: views that face the shared strip, then two that face the area's own objects.
    nv = cfg.views_per_area
    if nv < 4:
        raise InputError(f"views_per_area must be at least 4, got {nv}", field="views_per_area")
    ys = np.linspace(1.4, 3.6, nv - 2)
    facing = [np.array([0.5, y, 0.7 * np.arctan2(2.5 - y, split - 0.5)]) for y in ys]
    away = [np.array([0.3, y, np.pi + 0.3 * (2.5 - y)]) for y in (1.9, 3.1)]
    views_a_poses = facing + away
    views_b_poses = [np.array([2 * split - p[0], p[1], np.pi - p[2]]) for p in facing + away]
    first = np.array([0.8, 2.5, 0.0])
    route = [first, *views_a_poses]
    # detour: down to y = -1.5, east along it, up into B
    corner1 = np.array([1.0, -1.5, 0.0])
    corner2 = np.array([2 * split + 0.5, -1.5, np.pi / 2])
    ds = cfg.detour_steps
    leg1 = [route[-1] + (corner1 - route[-1]) * (k + 1) / (ds // 3) for k in range(ds // 3)]
    leg2 = [corner1 + (corner2 - corner1) * (k + 1) / (ds - 2 * (ds // 3)) for k in range(ds - 2 * (ds // 3))]
    leg3 = [corner2 + (views_b_poses[0] - corner2) * (k + 1) / (ds // 3) for k in range(ds // 3)]
    route += [*leg1, *leg2, *leg3]
    views_a = np.arange(1, 1 + nv)
    b0 = len(route) - 1  # leg3 ends at the first B view point
    route += views_b_poses[1:]
    views_b = np.arange(b0, b0 + nv)
    base_true = np.array([[p[0], p[1], np.arctan2(np.sin(p[2]), np.cos(p[2]))] for p in route])

    sigma = np.array([cfg.odom_sigma_xy_m, cfg.odom_sigma_xy_m, cfg.odom_sigma_yaw_rad])
    odom = []
    for k in range(len(base_true) - 1):
        d = relative_planar(base_true[k], base_true[k + 1])
        odom.append(d + rng.normal(0.0, 1.0, 3) * sigma)
    base_odom = np.array(odom)

    w, h = cfg.image_size
    K = np.array([[cfg.focal_px, 0.0, (w - 1) / 2], [0.0, cfg.focal_px, (h - 1) / 2], [0.0, 0.0, 1.0]])

    # People cross the robot's straight route (y = 2.5) about when the robot gets there.
    people = []
    half = 0.2
    for k in range(cfg.n_people):
        x0 = split + (k - (cfg.n_people - 1) / 2) * 1.2 + rng.uniform(-0.2, 0.2)
        speed = rng.uniform(0.4, 0.7)
        side = 1.0 if k % 2 == 0 else -1.0
        t_cross = (x0 - 1.0) / cfg.robot_speed_mps + rng.uniform(0.5, 1.5)
        y0 = 2.5 + side * speed * t_cross
        square = np.array(
            [[x0 - half, y0 - half], [x0 + half, y0 - half], [x0 + half, y0 + half], [x0 - half, y0 + half]]
        )
        people.append((square, np.array([0.0, -side * speed])))
    return DemoWorld(
        config=cfg,
        objects_center_m=centres,
        object_radius_m=cfg.object_radius_m,
        object_area=areas,
        split_x_m=split,
        scene=scene,
        handeye=handeye,
        T_base_hand_view=T_base_hand_view,
        base_true=base_true,
        base_odom=base_odom,
        odom_sigma=sigma,
        views_a=views_a,
        views_b=views_b,
        K=K,
        image_size=(w, h),
        people=people,
        start_xy=np.array([1.0, 2.5]),
        goal_xy=np.array([2 * split - 1.0, 2.5]),
        walls=_walls(split),
    )


def capture_view(world: DemoWorld, base_index: int) -> ViewCapture:
    """Render the frames the hand camera records at base pose ``base_index`` (true poses, true X).

    The hand steps sideways (along the camera's x axis) by ``config.step_m`` per frame.
    """
    cfg = world.config
    T_world_base = world.T_world_base_true(base_index)
    X = world.X_true
    step_cam = transform_from_rt(np.eye(3), [cfg.step_m, 0.0, 0.0])
    hands, frames = [], []
    noise_rng = np.random.default_rng([cfg.seed, 8100, base_index])
    range_true = np.empty(0)
    w, h = world.image_size
    for k in range(cfg.frames_per_view):
        # moving the camera by k steps along its own x axis: T_base_cam_k = T_base_cam_0 @ step^k
        T_base_cam = world.T_base_hand_view @ X @ np.linalg.matrix_power(step_cam, k)
        T_base_hand = T_base_cam @ invert_transform(X)
        img, rng_k = render(world.scene, T_world_base @ T_base_cam, (h, w), K=world.K, supersample=cfg.supersample)
        frames.append(img + noise_rng.normal(0.0, cfg.image_noise, img.shape))
        hands.append(T_base_hand)
        if k == 0:
            range_true = rng_k
    return ViewCapture(np.array(frames), np.array(hands), range_true)


def _demo_loader(seed: int = 0, small: bool = False) -> DemoWorld:
    cfg = DemoConfig.small(seed) if small else replace(DemoConfig(), seed=seed)
    return make_demo_world(cfg)


register(
    DatasetInfo(
        name="demo_world",
        kind="demo",
        description="Mobile manipulator in two adjacent areas: arm calibration session, textured floor and "
        "spheres to render, base odometry with a long detour, walking people (params: seed, small)",
        units_frames="metres, radians; world z up, base planar (x, y, yaw), camera OpenCV axes",
        source="synthetic, seeded (datasets/demo_world.py)",
        loader=_demo_loader,
        size_fn=lambda: "18 objects, 8 view points, 15 arm stations (default)",
    )
)
