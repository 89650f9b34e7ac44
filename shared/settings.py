"""One place for every parameter, with the paper's defaults.

Precedence (highest first): environment variables ``HUMANAV_<SECTION>__<FIELD>``
(e.g. ``HUMANAV_CONTROLLER__A0=30``), then the file named by ``HUMANAV_CONFIG``
(TOML, JSON, JSON5 or YAML, same nesting as the sections below), then the defaults
written here. ``get_settings()`` caches the result per process; ``load_settings()``
builds a fresh one (tests).

Each section owns the parameters of one block of the paper; the README's parameter
table is generated from these models (``humanav settings --markdown``).
"""

from __future__ import annotations

import json
import os
import tomllib
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource, SettingsConfigDict

REPO_ROOT = Path(__file__).resolve().parent.parent


class SettingsError(ValueError):
    """A settings file or environment value is invalid; ``problems`` has one line per bad field."""

    def __init__(self, message: str, problems: list[str] | None = None) -> None:
        self.problems = problems or [message]
        super().__init__(message)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class BusSettings(_Section):
    """Zenoh session parameters (see shared/bus/session.py)."""

    robot_id: str = Field("walker1", pattern=r"^[A-Za-z0-9_\-]+$", description="robot id in every key-expression")
    mode: Literal["client", "peer", "router"] = Field("client", description="zenoh session mode")
    connect: list[str] = Field(["tcp/127.0.0.1:7447"], description="endpoints to connect to (the router)")
    listen: list[str] = Field([], description="endpoints to listen on (explicit; loopback unless configured)")
    config_file: str | None = Field(None, description="json5 zenoh config file; its values are the base, the fields above override")
    heartbeat_period_s: float = Field(0.05, gt=0, description="service heartbeat period")
    heartbeat_timeout_s: float = Field(0.25, gt=0, description="a heartbeat older than this marks a peer stalled")
    status_period_s: float = Field(1.0, gt=0, description="period of the status/counters message")
    max_payload_bytes: int = Field(1_048_576, gt=0, description="decode refuses larger payloads")
    user: str | None = Field(None, description="zenoh user (ACL deployments)")
    password: str | None = Field(None, description="zenoh password (ACL deployments)")
    topology: Literal["router", "peer"] = Field(
        "router",
        description="router (secure default): every session is a client of the router, which authenticates and applies "
        "the ACL on every hop; peer: the services in bus.peer_services run zenoh peer mode on their own loopback port "
        "(assigned by the launcher) and link to each other directly, the router only for discovery, the API and the other "
        "services. Peer links are authenticated (bus.peer_users_file) but zenoh applies no ACL on them: see docs/topology.md",
    )
    peer_services: list[str] = Field(
        ["motor-bridge", "localiser", "controller"],
        description="bus.topology=peer: the control-chain services that run in peer mode with direct links",
    )
    peer_users_file: str | None = Field(
        None,
        description="peer mode: user:password dictionary a peer checks every session opening a direct link to it "
        "against (unauthenticated and unlisted users refused); list only the bus.peer_services users",
    )
    realtime: bool = Field(
        False,
        description="the bus.realtime_services and the router on SCHED_FIFO (priority 10), set before the session opens "
        "(needs root or CAP_SYS_NICE; without it a service says so and runs on): the control chain keeps its timing on a "
        "busy machine",
    )
    realtime_services: list[str] = Field(
        ["motor-bridge", "localiser", "controller"],
        description="bus.realtime: the services that run SCHED_FIFO (the control chain); the others — the API's route plans "
        "and map builds, the classifier — stay on the default scheduler, so a busy one cannot starve the machine",
    )


class MapSettings(_Section):
    active: str = Field("cross", description="the floor map the walker is on (bundled name or file path)")
    max_extent_m: float = Field(2000.0, gt=0, description="maps larger than this per side are rejected")
    max_vertices: int = Field(2_000_000, gt=0, description="maps with more vertices are rejected")
    occupancy_simplify_m: float = Field(0.05, ge=0, description="simplification tolerance of ROS occupancy polygons")
    ring_closure_tolerance_m: float = Field(
        0.001, ge=0, le=0.1,
        description="a read ring (polygon text, GeoJSON, danger zone) whose last vertex is this close to its first is "
        "closed exactly, and consecutive vertices this close are merged (CAD/MATLAB exports); counted in the map's "
        "import report. Farther apart is an error",
    )  # fmt: skip


class PRMSettings(_Section):
    density_per_m2: float = Field(4.0, gt=0, description="PRM nodes per m² of free space (paper: 4)")
    clearance_m: float = Field(0.2, ge=0, description="obstacle inflation for nodes and edges")
    k_neighbours: int = Field(10, ge=2, description="k-nearest connections per node")
    max_edge_m: float = Field(2.5, gt=0, description="longest PRM edge")
    seed: int = Field(0, description="default random seed")
    wall_penalty: float = Field(
        2.0, ge=0, description="edge cost factor near walls (not in the paper: keeps shortest paths off the walls)"
    )
    comfort_m: float = Field(0.6, ge=0, description="distance beyond the clearance where the wall penalty vanishes")


class PathSettings(_Section):
    min_pair_distance_m: float = Field(5.0, ge=0, description="minimum start/goal distance for random pairs")
    cross_paths: int = Field(1800, gt=0, description="paths of the cross protocol (equal thirds L/R/S)")
    max_repairs: int = Field(6, ge=0, description="split-and-refit retries before a path is dropped")
    densify_m: float = Field(1.5, gt=0, description="longest spline span after densification")
    sample_ds_m: float = Field(0.1, gt=0, description="arc-length sampling step δs (paper: 0.1 m)")
    start_method: Literal["auto", "spawn", "fork"] = Field("auto", description="worker start method: auto = fork only without zenoh/torch loaded, else spawn")
    shortcut_clearance_m: float = Field(0.5, ge=0, description="clearance a shortcut segment must keep from walls")
    check_margin_m: float = Field(0.1, ge=0, description="every spline sample must be this far inside free space")
    lazy_densify: bool = Field(
        True, description="densify only spans that collided (wider, more human turns); false: densify every long span"
    )
    max_swing_m: float = Field(
        1.5, ge=0, description="a spline span may leave its chord by at most this much before it is split (0: off)"
    )
    jitter_m: float = Field(
        0.3, ge=0, description="generated paths: random offset (std) of the kept turn waypoints, varies the turns"
    )


class WindowSettings(_Section):
    n: int = Field(12, ge=3, description="samples per window (paper: 12)")
    ds_m: float = Field(0.1, gt=0, description="arc-length step between samples δs (paper: 0.1 m)")
    stride: int = Field(1, ge=1, description="window stride when building datasets")
    label_protocol: Literal["geometric", "paper"] = Field("geometric", description="default window label protocol")
    turn_threshold_rad: float = Field(0.12, gt=0, description="geometric labels: |Δθ| over a window above this is a turn")
    straight_threshold_rad: float = Field(0.06, gt=0, description="geometric labels: |Δθ| below this is straight")
    min_step_m: float = Field(0.05, ge=0, description="live reconstruction: poses closer than this to the last kept one are dropped")
    smooth_span_m: float = Field(1.0, gt=0, description="live reconstruction: Savitzky–Golay span on x(s), y(s) (too long kills turns, too short amplifies noise)")
    smooth_order: int = Field(3, ge=2, le=5, description="live reconstruction: Savitzky–Golay polynomial order")
    max_gap_m: float = Field(2.0, gt=0, description="live reconstruction: a pose jump longer than this restarts the path")
    max_dt_s: float = Field(2.0, gt=0, description="live reconstruction: no pose for this long restarts the path")


class ClassifierSettings(_Section):
    model: str = Field("default", description="model name under models/ (or a path)")
    latent: int = Field(5, ge=1, description="Net1 latent size m (paper: 5)")
    torch_threads: int = Field(1, ge=1, description="torch intra-op threads in online use")
    epochs_paper: int = Field(300, gt=0)
    batch_paper: int = Field(64, gt=0)
    lr: float = Field(1e-3, gt=0)
    seed: int = Field(0)
    train_threads: int = Field(1, ge=1, description="torch threads while training (1 is fastest on a shared 2-core CPU)")
    train_paths: int = Field(1800, gt=0, description="cross-protocol paths generated for training (paper: 1800)")
    rotation: Literal["none", "random"] = Field("random", description="training augmentation: rotate every path by a random angle (real tracks have any heading)")
    rotation_copies: int = Field(1, ge=1, description="rotated copies per training path")


class BehaviouralMapSettings(_Section):
    cell_m: float = Field(1.0, gt=0, description="grid cell size (paper: 1 m)")
    min_free_fraction: float = Field(0.1, ge=0, le=1, description="cells with less free area are excluded")
    min_samples_per_cell: int = Field(30, ge=1, description="coverage target: windows per reachable cell")
    mode_merge_rad: float = Field(0.6, gt=0, description="directions closer than this join one behaviour mode")
    near_route_cells: int = Field(2, ge=0, description="cells around the route that inherit the nearest route reference")
    match_tolerance_rad: float = Field(
        0.35, gt=0, description="route reference: a mode matches the route in a cell only if its heading is this close to the route's (else the route's own θ, κ are the reference, support 0)"
    )
    accept_tolerance_rad: float = Field(
        0.6, ge=0, le=3.1416,
        description="route reference: a cell's behaviour mode is goal-directed (its class accepted by ε) if its heading is this close to the route's there",
    )
    accept_min_prior: float = Field(0.05, ge=0, le=1, description="route reference: goal-directed modes with a smaller prior are not accepted")
    population_clearances_m: list[Annotated[float, Field(ge=0, le=5)]] = Field(
        [0.6], max_length=8,
        description="build: the first round (random and place pairs) is repeated on a roadmap of each of these clearances: people who keep further from walls than prm.clearance_m (not in the paper)",
    )
    reachable_min_fraction: float = Field(
        0.05, ge=0, le=1,
        description="coverage counts a valid cell only if this fraction of it is reachable by paths (free space shrunk by prm.clearance_m, largest roadmap component)",
    )
    mean_windows_per_cell: int = Field(
        150, ge=0, description="build: the first (random-pairs) round aims at this many windows per reachable cell on average (on large maps at most 200 paths beyond twice the coverage target)"
    )
    max_windows_per_cell: int = Field(
        1000, ge=0, description="build: windows ending in a cell that already has this many are not classified (0 = no cap)"
    )
    max_paths: int = Field(20000, gt=0, description="build: cap on synthetic paths over all coverage rounds")
    max_rounds: int = Field(16, ge=1, description="build: cap on coverage rounds (first round random pairs, then paths aimed at uncovered cells)")
    window_stride: int = Field(1, ge=1, description="build: stride between the windows of a path")
    min_mode_windows: int = Field(3, ge=1, description="behaviour modes with fewer windows are dropped")
    min_mode_fraction: float = Field(0.02, ge=0, le=1, description="behaviour modes with a smaller share of their cell's windows are dropped")


class ControllerSettings(_Section):
    rate_hz: float = Field(50.0, gt=0, description="control loop rate when trigger=timer")
    trigger: Literal["timer", "pose"] = Field("pose", description="compute on every pose, or on a fixed timer")
    law: Literal["behavioural", "baseline", "fixed-lambda", "unguided"] = Field(
        "behavioural", description="guidance law: the paper's behavioural law, the Andreetto-style baseline, fixed-lambda (the same law, λ ≡ 1, the route's own heading and curvature as reference), or unguided (no torque ever: a plain rollator, the comparator)")
    a0: float = Field(25.0, description="τ_α stiffness base (paper: 25)")
    a1: float = Field(15.0, description="τ_α stiffness gain on λ (paper: 15)")
    b0: float = Field(15.0, description="τ_α damping base (paper: 15)")
    b1: float = Field(10.0, description="τ_α damping gain on λ (paper: 10)")
    beta_a0: float = Field(25.0, description="τ_β stiffness (paper: 25)")
    beta_a1: float = Field(0.0, description="τ_β stiffness gain on λ (paper ambiguous; 0 = unmodulated)")
    beta_b0: float = Field(25.0, description="τ_β damping (paper: 25)")
    beta_b1: float = Field(0.0, description="τ_β damping gain on λ")
    modulate_beta: bool = Field(True, description="multiply τ_β by λ too (the paper is ambiguous; False = literal τ = λ·τ_α + τ_β)")
    turnaround_band_rad: float = Field(
        0.785, ge=0, le=1.571,
        description="a heading error within this of ±π (the walker comes round either way) is taken the way the wheels "
        "already turn, by every law, rather than fighting the person's turn (0 = always the shorter way)")
    torque_limit_nm: float = Field(8.0, gt=0, description="command saturation per wheel")
    opposition_effort_nm: float = Field(3.0, gt=0, description="person's counter-effort that counts as opposition")
    opposition_time_s: float = Field(0.8, gt=0, description="opposition lasting this long disengages guidance")
    disengage_s: float = Field(5.0, ge=0, description="guidance stays off this long after opposition")
    confidence_timeout_s: float = Field(0.5, gt=0, description="no confidence for this long → safe behaviour")
    epsilon_cell: Literal["window", "walker"] = Field("window", description="ε = confidence in the reference class of the cell where the classified window ends (window) or of the walker's cell")
    accept_modes: bool = Field(True, description="ε = Σ confidence over the classes of the window cell's goal-directed behaviour modes (False: the reference class c* alone, as the paper writes it)")
    accept_turning: bool = Field(
        True, description="ε also accepts left (right) while the walker's heading plus (minus) the labels' turn threshold, and straight while the walker's heading, is within bmap.accept_tolerance_rad of a goal-directed mode of any class: a turn that keeps a person on a way to the goal is no deviation (False: only the modes' own classes)")
    ambiguous_band: bool = Field(True, description="a reference turn within the labels' ambiguous band accepts turn and straight (ε = sum)")
    safe_behaviour: Literal["zero", "max_lambda"] = Field("zero", description="on confidence timeout: zero torque, or λ=1")
    pose_timeout_s: float = Field(0.2, gt=0)
    goal_blend_s: float = Field(1.0, ge=0, description="reference blend time after a goal change")
    goal_tolerance_m: float = Field(
        0.5, gt=0,
        description="the goal counts as reached within this distance: every mission's goal tolerance (shared.guidance.missions), "
        "the simulator's goal event and the demo metrics",
    )
    obstacle_margin_m: float = Field(
        0.5, ge=0, description="detour: gap kept between the walker's footprint and an obstacle's disc (at its predicted position)"
    )
    detour_wall_margin_m: float = Field(
        0.1, ge=0, description="detour: gap kept between the walker's footprint and the walls (or the route's own, where the route is closer)"
    )
    detour_horizon_m: float = Field(6.0, gt=0, description="detour: obstacles conflicting with the route farther ahead than this get none (yet)")
    detour_prediction_s: float = Field(6.0, gt=0, description="detour: obstacles are predicted at constant velocity up to this far ahead")
    detour_late_s: float = Field(
        1.0, ge=0, description="detour: the walker may arrive this much later than at its current speed (people slow near others): "
        "clearance is checked against the obstacle over that time band"
    )
    detour_early_s: float = Field(0.3, ge=0, description="detour: … and this much earlier")
    detour_min_speed_mps: float = Field(0.3, gt=0, description="detour: the walker's speed used for the prediction is at least this")
    detour_max_kappa_1pm: float = Field(1.5, gt=0, description="detour: curvature limit of a detour")
    detour_replan_s: float = Field(0.1, ge=0, description="detour: replanned at most this often while obstacles are tracked")
    detour_block_s: float = Field(
        2.0, ge=0, description="no safe detour: steering stops (mode blocked) once the walker, going on at its speed, would be within the margin of the obstacle in less than this; before, guidance goes on along the route"
    )
    obstacle_max_range_m: float = Field(15.0, gt=0, description="obstacles farther than this from the walker are rejected (counted)")
    max_obstacles: int = Field(32, ge=1, le=1000, description="obstacles kept at once; beyond, the farthest is dropped (counted)")
    obstacle_max_ttl_s: float = Field(2.0, gt=0, description="an obstacle's ttl_s is capped to this")
    obstacle_max_age_s: float = Field(0.5, gt=0, description="obstacle messages older than this (stamp) are rejected as stale (counted)")
    baseline_k0: float = Field(10.0, description="baseline law stiffness at zero deviation")
    baseline_k1: float = Field(40.0, description="baseline stiffness gain per metre of deviation")
    baseline_d0: float = Field(8.0)
    baseline_d1: float = Field(20.0)


class WalkerSettings(_Section):
    wheelbase_m: float = Field(0.6, gt=0, description="rear axle to front axle")
    track_m: float = Field(0.5, gt=0, description="distance between the front wheels")
    rear_track_m: float = Field(0.55, gt=0, description="distance between the rear wheels")
    rear_wheel_radius_m: float = Field(0.1, gt=0)
    encoder_ticks_per_rev: int = Field(4096, gt=0)
    alpha_limit_rad: float = Field(1.2, gt=0, description="front wheel angle limit")
    steer_inertia: float = Field(
        0.5, gt=0,
        description="front wheel steering inertia kg·m², reflected through the steering gearbox (motor rotor × ratio²); "
        "with the paper's damping gains (b up to 25 N·m·s) and a 100 Hz command hold a smaller value makes the loop unstable",
    )
    steer_friction: float = Field(1.0, ge=0, description="front wheel viscous friction N·m·s (gearbox + tyre scrub)")
    body_radius_m: float = Field(0.33, gt=0, description="collision footprint: radius of the circle around the walker body")
    body_offset_m: float = Field(0.3, description="footprint centre ahead of the rear axle")


class MotorSettings(_Section):
    # a str, not a Literal: a driver registered with services.motor_bridge.drivers.register_driver, or
    # "package.module:factory" (imported and registered by the motor bridge); unknown names fail at start-up
    driver: str = Field("sim", pattern=r"^[A-Za-z_][\w.-]*(:[A-Za-z_][\w.]*)?$", description="motor bridge driver")
    rate_hz: float = Field(100.0, gt=0, description="odometry publication rate")
    watchdog_s: float = Field(0.1, gt=0, description="no fresh command for this long → zero torque")
    max_command_age_s: float = Field(0.2, gt=0, description="older commands are rejected")
    torque_limit_nm: float = Field(8.0, gt=0, description="applied torque saturation")
    max_command_nm: float = Field(20.0, gt=0, description="commands beyond this are rejected as out of range")
    require_controller_heartbeat: bool = Field(True, description="zero torque when the controller's heartbeat is stale or its liveliness lost")
    hardware_device: str = Field("/dev/ttyUSB0", description="serial device of the real driver")
    side_outputs_wait_s: float = Field(0.003, ge=0, description="each tick publishes what the control chain reads (odometry, wheels) first and the rest (motor state, markers, the simulator's person, people and scan) once the command answering that odometry is in, or after this long: the other subscribers' work stays off the chain (0 = all at once)")


class LocaliserSettings(_Section):
    odom_sigma_m: float = Field(0.01, gt=0)
    odom_sigma_rad: float = Field(0.01, gt=0)
    marker_sigma_m: float = Field(0.03, gt=0)
    marker_sigma_rad: float = Field(0.03, gt=0)
    jump_threshold_m: float = Field(1.0, gt=0, description="pose jumps larger than this reset the path")
    initial_pose: list[float] | None = Field(None, min_length=3, max_length=3, description="[x, y, θ] start pose; None = from the first marker sighting")
    gate_chi2: float = Field(16.0, gt=0, description="marker fixes with a larger Mahalanobis distance² are rejected")
    history_s: float = Field(10.0, ge=0, description="recent poses kept for the pose/history queryable (a restarted reconstructor refills from it)")
    use_ticks: bool = Field(True, description="dead-reckon from cumulative encoder ticks (a dropped odometry message loses no travel)")
    initial_pose_max_age_s: float = Field(5.0, gt=0, description="an initial pose message (pose/initial) older than this, or more than this in the future, is rejected (a replayed or delayed one)")
    public_pose_delay_s: float = Field(0.002, ge=0, le=0.05, description="each pose goes to the controller first (pose/control) and to everyone else (pose) this much later: the other subscribers' work stays off the control chain (0 = both at once)")


class PedestrianSpec(_Section):
    """Another person in the simulated world (``sim.scenario.pedestrians``; see shared/sim/crowd.py)."""

    kind: Literal["scripted", "recorded"] = Field("scripted", description="scripted: a straight walk; recorded: a real track replayed")
    id: str | None = Field(None, pattern=r"^[A-Za-z0-9_\-]+$", max_length=32, description="name (None = p1, p2 …)")
    at: list[float] | None = Field(None, min_length=2, max_length=2, description="[x, y] where it crosses (None: route_s_m)")
    route_s_m: float = Field(4.0, ge=0, description="… else the point this far along the person's own path")
    lateral_m: float = Field(0.0, description="the crossing point moved this far to the left of the person's path (negative: right)")
    t_s: float = Field(6.0, description="when it passes that point (s after the person starts walking)")
    heading_rad: float | None = Field(None, description="walking direction (None = across the person's path, from side)")
    side: Literal["left", "right"] = Field("left", description="the side of the person's path it comes from (heading None)")
    speed_mps: float = Field(1.2, gt=0, le=3.0, description="scripted walking speed")
    radius_m: float = Field(0.25, gt=0, le=1.0, description="body radius")
    length_m: float | None = Field(None, gt=0, description="scripted: walk this far, centred on the crossing point (None = wall to wall)")
    dataset: str = Field("thor3", description="recorded: thor3, eth_ucy/<file stem> (e.g. eth_ucy/students003) or a file path")
    track: int | None = Field(None, description="recorded: the person id in the dataset (None = chosen by the scenario seed)")


class SimScenario(_Section):
    """One simulated run (HUMANAV_SIM__SCENARIO as JSON): where the person starts, where they go, who they are."""

    map: str | None = Field(None, description="map name or path (None = maps.active)")
    start: list[float] = Field(..., min_length=2, max_length=3, description="[x, y] or [x, y, θ] start pose (θ None = towards the path)")
    goal: list[float] | str = Field(..., description="the mission goal: [x, y] or a place name")
    profile: str = Field("diligent", description="person profile name (sim.profiles / shared/data/people.json)")
    wrong_goal: list[float] | str | None = Field(None, description="wrong exit for 'wrong_exit' profiles (None = chosen automatically)")
    seed: int = Field(0, description="person noise seed")
    yielding: float | None = Field(None, ge=0, le=1, description="override the profile's yielding")
    start_delay_s: float = Field(0.0, ge=0, description="the person stands still this long after the simulator starts (time to send the destination)")
    track: list[Annotated[list[float], Field(min_length=2, max_length=2)]] | None = Field(
        None, max_length=20000, description="a recorded walk [[x, y], …] that a profile with intent 'track' walks as its own path")
    track_file: str | None = Field(None, max_length=4096, description="where scenario.track came from (reported, not read)")
    timeout_s: float | None = Field(
        None, gt=0, description="this run's time limit (None = sim.mission_timeout_s); a recorded walk's run gets sim.track_time_factor × its unguided walking time"
    )
    alone_s: float | None = Field(
        None, ge=0, description="a recorded walk: the time its person takes to the goal alone, no torque (reported; set by demo --tracks planning)")
    start_file: str | None = Field(
        None, description="the person also waits until this file exists (the scenario runner creates it once the controller has the mission; at most 60 s)"
    )
    pedestrians: list[PedestrianSpec] = Field(default_factory=list, max_length=64, description="other people in the world")


class SimSettings(_Section):
    rate_hz: float = Field(100.0, gt=0, description="simulator integration rate (sub-steps of a motor-bridge tick)")
    camera_range_m: float = Field(1.0, gt=0, description="floor camera: markers farther than this from the camera are not seen")
    camera_fov_rad: float = Field(1.2, gt=0, description="floor camera: full horizontal field of view")
    camera_dropout: float = Field(0.1, ge=0, le=1, description="probability that a visible marker is missed in a frame")
    camera_sigma_m: float = Field(0.02, ge=0, description="marker position noise (per axis, robot frame)")
    camera_sigma_rad: float = Field(0.02, ge=0, description="marker orientation noise")
    camera_rate_hz: float = Field(15.0, gt=0, description="camera frame rate")
    camera_offset_m: float = Field(0.35, description="camera position ahead of the rear axle")
    encoder_sigma: float = Field(0.002, ge=0, description="relative noise of each rear-wheel encoder increment")
    speed_mps: float = Field(0.6, gt=0, description="push speed of the driver without a scenario (straight push)")
    seed: int = Field(0)
    scenario: SimScenario | None = Field(None, description="the run: start, goal, profile, map (JSON in HUMANAV_SIM__SCENARIO)")
    profiles: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="extra or overriding person profiles: name → parameters (see shared/sim/people.py)"
    )
    profiles_file: str | None = Field(None, description="JSON/TOML/YAML file of person profiles merged over shared/data/people.json")
    perception_threshold_nm: float = Field(
        0.5, ge=0, description="metrics: |τ| above this (max of both wheels) counts as an intervention the person feels"
    )
    mission_timeout_s: float = Field(40.0, gt=0, description="scenario runner: a run ends after this long without reaching the goal")
    track_time_factor: float = Field(
        3.0, gt=0, description="scenario runner: a recorded walk's run (demo --tracks) lasts this × the time the same person takes to their goal "
        "alone (no torque, simulated when the runs are planned; × the walk's length ÷ the person's speed if alone they do not get there), "
        "at least mission_timeout_s (--timeout overrides both)"
    )
    replan_clearance_m: float = Field(
        0.4, ge=0.0, le=2.0, description="a persuaded simulated person replans to the mission goal on a roadmap with this clearance, so the walker's body (walker.body_radius_m) fits the path (0 = the default roadmap)")
    pedestrian_rate_hz: float = Field(20.0, gt=0, description="the sim driver publishes the pedestrians' ground truth (sim/pedestrians) this often")
    laser_rate_hz: float = Field(0.0, ge=0, description="simulated planar laser scans on `scan` (0 = off; perception.source = scan reads them)")
    laser_beams: int = Field(360, ge=2, le=8192, description="simulated laser: beams per scan over laser_fov_rad")
    laser_fov_rad: float = Field(4.71, gt=0, le=6.2832, description="simulated laser: field of view")
    laser_range_m: float = Field(10.0, gt=0, description="simulated laser: maximum range")
    laser_sigma_m: float = Field(0.02, ge=0, description="simulated laser: range noise")
    laser_offset_m: float = Field(0.35, description="simulated laser: position ahead of the rear axle")


class PerceptionSettings(_Section):
    """The perception service: a source of detections (plug-in), a tracker, obstacles on the bus (services/perception)."""

    source: str = Field("sim", pattern=r"^[A-Za-z0-9_\-]+$", description="detection source: sim (simulated range sensor), scan (laser scans on `scan`), none, or a registered plug-in")
    rate_hz: float = Field(10.0, gt=0, le=100.0, description="tracker update and obstacle publication rate")
    range_m: float = Field(8.0, gt=0, description="sim sensor: people farther than this are not seen")
    fov_rad: float = Field(4.71, gt=0, le=6.2832, description="sim sensor: full field of view (forward)")
    sigma_m: float = Field(0.05, ge=0, description="sim sensor: position noise per axis")
    dropout: float = Field(0.1, ge=0, le=1, description="sim sensor: probability that a visible person is missed in a frame")
    offset_m: float = Field(0.35, description="sim sensor: position ahead of the rear axle")
    occlusion: bool = Field(True, description="sim sensor: walls and nearer people hide people behind them")
    seed: int = Field(0, description="sim sensor noise seed")
    gate_m: float = Field(1.0, gt=0, description="tracker: a detection farther than this from a track's prediction starts a new track")
    confirm_hits: int = Field(2, ge=1, description="tracker: detections before a track is published")
    track_timeout_s: float = Field(0.6, gt=0, description="tracker: a track without a detection for this long expires")
    accel_sigma_mps2: float = Field(1.0, gt=0, description="tracker: process noise of the constant-velocity model")
    meas_sigma_m: float = Field(0.08, gt=0, description="tracker: measurement noise of a detection")
    max_tracks: int = Field(64, ge=1, le=1000, description="tracker: tracks kept at once (the farthest are dropped, counted)")
    max_detections: int = Field(200, ge=1, description="detections per frame beyond this are dropped (counted)")
    obstacle_ttl_s: float = Field(0.5, gt=0, description="ttl_s of the published obstacles")
    person_radius_m: float = Field(0.3, gt=0, description="radius given to a detected person (a scan cluster: at least this)")
    cluster_gap_m: float = Field(0.25, gt=0, description="scan: consecutive points farther apart than this start a new cluster")
    cluster_min_points: int = Field(2, ge=1, description="scan: clusters with fewer points are noise")
    cluster_max_width_m: float = Field(1.2, gt=0, description="scan: wider clusters are not a person (a wall, a table) and are ignored")
    wall_filter_m: float = Field(0.2, ge=0, description="scan: points this close to a wall of the map are the wall (needs the map)")


class ApiSettings(_Section):
    host: str = Field("127.0.0.1", description="bind address (loopback by default)")
    port: int = Field(8000, gt=0, lt=65536)
    token: str = Field("change-me", description="bearer token for mutating endpoints")
    data_dir: str = Field("data", description="SQLite registry + artefacts")
    max_upload_bytes: int = Field(20_000_000, gt=0, description="larger request bodies are refused with 413")
    robots: list[str] = Field(["walker1"], description="robots known before they are seen on the bus")
    default_map: str | None = Field(None, description="map id for a destination when neither the request nor the robot's mission names one (None = maps.active)")
    register_bundled: bool = Field(True, description="register the bundled maps (with their shipped behavioural maps) at first start")
    events_hz: float = Field(10.0, ge=1.0, le=100.0, description="rate of the live status stream (/robots/{id}/events)")
    pose_max_age_s: float = Field(5.0, ge=0, description="a pose older than this cannot start a mission (0 = no limit)")
    max_jobs: int = Field(1, ge=1, description="concurrent behavioural-map build processes")
    plan_process: bool = Field(True, description="destinations' route plans in a worker process of their own (spawned on first use or by the warm-up), off the API's interpreter lock; False = in the API process, one at a time")
    pose_confirm_s: float = Field(1.0, ge=0, le=30, description="POST /robots/{id}/pose waits this long for the localiser's first pose from the new initial pose (200); none by then: 202 (0 = do not wait)")
    snapshot_timeout_s: float = Field(2.0, gt=0, le=60, description="POST /robots/{id}/snapshot waits this long for the recorder's answer (none: 503)")


class RecordSettings(_Section):
    """The bus recorder (``humanav record``, services/recorder.py) and incident snapshots."""

    dir: str | None = Field(None, description="directory of recordings (snapshots in its snapshots/); None = <api.data_dir>/recordings")
    keys: list[str] = Field(["**"], min_length=1, description="key expressions under humanav/<robot>/ to record")
    continuous: bool = Field(True, description="write every sample to rolling files (False: snapshots only)")
    split_bytes: int = Field(256_000_000, ge=100_000, description="start a new file after this many bytes")
    split_s: float = Field(600.0, gt=0, description="start a new file after this many seconds")
    max_total_bytes: int = Field(2_000_000_000, ge=1_000_000, description="continuous recordings beyond this total on disk are deleted, oldest first")
    queue_max: int = Field(200_000, ge=100, description="samples waiting to be written; a sample beyond this is dropped and counted (the bus is never blocked)")
    chunk_bytes: int = Field(1_000_000, ge=1_000, description="MCAP chunk size (uncompressed bytes)")
    chunk_s: float = Field(1.0, gt=0, description="a chunk is closed at least this often: what a kill -9 of the recorder can lose")
    compression: Literal["zstd", "lz4", "none"] = Field("zstd", description="MCAP chunk compression")
    snapshot_s: float = Field(30.0, ge=0, description="incident snapshots: seconds of bus traffic kept in memory (0 = no snapshots)")
    snapshot_max_bytes: int = Field(64_000_000, ge=10_000, description="incident snapshots: memory cap of the ring buffer")
    snapshot_on: list[Literal["disengaged", "degraded", "stale", "fault", "api"]] = Field(
        ["disengaged", "degraded", "stale", "fault", "api"],
        description="what writes a snapshot: guidance disengages, the controller degrades, the motor bridge goes stale or faults, POST /robots/{id}/snapshot",
    )
    snapshot_min_interval_s: float = Field(10.0, ge=0, description="automatic snapshots of one kind at most this often (requests from the API always)")
    max_snapshots: int = Field(100, ge=1, description="snapshot files kept (oldest deleted)")
    nice: int = Field(10, ge=0, le=19, description="the recorder's CPU priority (nice level): on a busy machine the control loop's processes come first, the queue absorbs the wait")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="HUMANAV_", env_nested_delimiter="__", extra="forbid", validate_assignment=True
    )

    bus: BusSettings = BusSettings()
    maps: MapSettings = MapSettings()
    prm: PRMSettings = PRMSettings()
    paths: PathSettings = PathSettings()
    windows: WindowSettings = WindowSettings()
    classifier: ClassifierSettings = ClassifierSettings()
    bmap: BehaviouralMapSettings = BehaviouralMapSettings()
    controller: ControllerSettings = ControllerSettings()
    walker: WalkerSettings = WalkerSettings()
    motor: MotorSettings = MotorSettings()
    localiser: LocaliserSettings = LocaliserSettings()
    sim: SimSettings = SimSettings()
    perception: PerceptionSettings = PerceptionSettings()
    api: ApiSettings = ApiSettings()
    record: RecordSettings = RecordSettings()

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        return (init_settings, env_settings, _FileSource(settings_cls))


def read_config_file(path: str | Path) -> dict[str, Any]:
    """Parse a TOML / JSON / JSON5 / YAML settings file into a dict."""
    p = Path(path)
    if not p.is_file():
        raise SettingsError(f"settings file {p} does not exist (HUMANAV_CONFIG)")
    text = p.read_text(encoding="utf-8")
    try:
        if p.suffix == ".toml":
            data: Any = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text) or {}
        elif p.suffix == ".json5":
            import json5

            data = json5.loads(text)
        else:
            data = json.loads(text)
    except Exception as exc:  # noqa: BLE001 - re-raised with the file named
        raise SettingsError(f"settings file {p}: cannot parse: {exc}") from exc
    if not isinstance(data, dict):
        raise SettingsError(f"settings file {p}: top level must be a mapping of sections")
    return data


class _FileSource(PydanticBaseSettingsSource):
    def get_field_value(self, field: Any, field_name: str) -> tuple[Any, str, bool]:  # pragma: no cover
        return None, field_name, False

    def __call__(self) -> dict[str, Any]:
        path = os.environ.get("HUMANAV_CONFIG")
        return read_config_file(path) if path else {}


ENV_PREFIX = "HUMANAV_"


def _env_name(loc: tuple[Any, ...]) -> str:
    return ENV_PREFIX + "__".join(str(p).upper() for p in loc[:2])


def _known(section: str) -> list[str]:
    f = Settings.model_fields.get(section)
    model = f.annotation if f is not None else None
    return list(model.model_fields) if isinstance(model, type) and issubclass(model, BaseModel) else []


def _suggest(word: str, options: list[str]) -> str:
    import difflib

    def look(w: str) -> str:  # O for 0, l for 1: the typos difflib cannot tell apart
        return w.lower().translate(str.maketrans("oli", "011"))

    same = [o for o in options if look(o) == look(word)]
    close = same or difflib.get_close_matches(word, options, n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def unknown_env_settings(environ: Any = None) -> list[str]:
    """One line per ``HUMANAV_<SECTION>__<FIELD>`` variable whose section does not exist (pydantic-settings
    ignores those silently; an unknown field of a known section is a validation error)."""
    environ = os.environ if environ is None else environ
    sections = list(Settings.model_fields)
    out = []
    for name in sorted(environ):
        if not name.startswith(ENV_PREFIX) or "__" not in name[len(ENV_PREFIX):]:
            continue  # HUMANAV_CONFIG, HUMANAV_LOG_LEVEL, HUMANAV_PASSWORD_<USER>… are not settings fields
        section = name[len(ENV_PREFIX):].split("__", 1)[0].lower()
        if section not in sections:
            out.append(f"{name}: unknown settings section {section!r}{_suggest(section, sections)}; "
                       f"sections: {', '.join(sections)}")
    return out


def _problems(exc: Any, environ: Any) -> list[str]:
    """A pydantic ValidationError → one line per bad field: where it came from, the value, what is wrong."""
    lines = []
    source = f" (settings file {environ['HUMANAV_CONFIG']})" if environ.get("HUMANAV_CONFIG") else ""
    for e in exc.errors(include_url=False):
        loc = tuple(e.get("loc", ()))
        where = ".".join(str(p) for p in loc) or "settings"
        env = _env_name(loc) if len(loc) >= 2 else ""
        origin = f"{env}={environ[env]!r}" if env in environ else f"value {e.get('input')!r}{source}"
        if e.get("type") == "extra_forbidden":
            if len(loc) == 1:
                sections = list(Settings.model_fields)
                lines.append(f"{where}: unknown settings section{_suggest(str(loc[0]), sections)}{source}")
            else:
                known = _known(str(loc[0]))
                lines.append(f"{where}: unknown setting{_suggest(str(loc[-1]), known)} ({origin}); "
                             f"{loc[0]} has: {', '.join(known)}")
            continue
        lines.append(f"{where}: {e.get('msg', 'invalid')} ({origin})")
    return lines or [str(exc)]


def load_settings(**overrides: Any) -> Settings:
    """Settings from the defaults, ``HUMANAV_CONFIG`` and the environment (and ``overrides``); a bad value
    or an unknown name raises :class:`SettingsError` with one line per problem."""
    environ = dict(os.environ)
    unknown = unknown_env_settings(environ)
    try:
        settings = Settings(**overrides)
    except SettingsError:
        raise
    except Exception as exc:  # pydantic ValidationError: say which value is wrong
        problems = unknown + _problems(exc, environ) if hasattr(exc, "errors") else [*unknown, str(exc)]
        raise SettingsError("invalid settings: " + "; ".join(problems), problems) from None
    if unknown:
        raise SettingsError("invalid settings: " + "; ".join(unknown), unknown)
    return settings


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return load_settings()


def settings_markdown() -> str:
    """The README parameter table."""
    rows = ["| setting | default | env | description |", "|---|---|---|---|"]
    for sec_name, sec_field in Settings.model_fields.items():
        sec_model = sec_field.annotation
        assert isinstance(sec_model, type) and issubclass(sec_model, BaseModel)
        for name, f in sec_model.model_fields.items():
            env = f"HUMANAV_{sec_name.upper()}__{name.upper()}"
            rows.append(f"| `{sec_name}.{name}` | `{f.default!r}` | `{env}` | {f.description or ''} |")
    return "\n".join(rows)
