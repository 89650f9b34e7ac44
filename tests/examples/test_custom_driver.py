"""A motor driver of your own, tested against the real motor bridge and controller processes.

Needs only ``pip install humanav`` (its pytest plugin brings the ``humanav_*`` fixtures) and ``pytest``.
"""

import json
import time

from services.motor_bridge.drivers import Reading
from shared.bus.messages import CellReference, Confidence, Mission, MotorState, Pose, SteeringCommand


class FileDriver:
    """Writes every torque it is told to apply to ``motor.hardware_device``, one JSON line each (a stand-in
    for a serial motor controller); the walker does not move."""

    name = "file"

    def __init__(self, settings):
        self.out = open(settings.motor.hardware_device, "a", buffering=1)

    def step(self, dt, torque_left_nm, torque_right_nm):
        self.apply(torque_left_nm, torque_right_nm)
        return Reading(0.0, 0.0, 0, 0, 0.0, 0.0, 0.0, 0.0)

    def apply(self, torque_left_nm, torque_right_nm):
        self.out.write(json.dumps([torque_left_nm, torque_right_nm]) + "\n")

    def close(self):
        self.out.close()


def applied(device):
    """The torques the driver was told to apply, in order."""
    return [tuple(json.loads(line)) for line in device.read_text().splitlines()]


def test_a_stale_command_leaves_zero_torque(humanav_start, humanav_bus, tmp_path):
    device = tmp_path / "motor.jsonl"
    humanav_start("motor-bridge", driver=FileDriver,
                  settings={"motor.hardware_device": str(device), "motor.require_controller_heartbeat": False})
    keys = humanav_bus.keys
    humanav_bus.expect(keys.motor_state, MotorState, lambda m: m.driver == "file" and m.state == "idle")

    humanav_bus.publish(keys.steering, SteeringCommand(seq=1, torque_left_nm=2.0, torque_right_nm=-1.0, mode="guiding"))
    humanav_bus.expect(keys.motor_state, MotorState, lambda m: m.state == "ok" and m.applied_left_nm == 2.0)
    # no newer command: after motor.watchdog_s the bridge zeroes the torque (state "stale")
    humanav_bus.expect(keys.motor_state, MotorState, lambda m: m.state == "stale" and m.applied_left_nm == 0.0)
    # a command stamped a second ago is refused, never applied
    humanav_bus.publish(keys.steering, SteeringCommand(seq=2, torque_left_nm=5.0, torque_right_nm=5.0, mode="guiding",
                                                       stamp_s=time.time() - 1.0))
    humanav_bus.status("motor-bridge", pred=lambda s: s.counters.get("rejected.steering.old", 0) >= 1)
    torques = applied(device)
    assert (2.0, -1.0) in torques and (5.0, 5.0) not in torques and torques[-1] == (0.0, 0.0)


def corridor_mission():
    """A 20 m straight route along y = 2.5 with a straight reference in every cell."""
    xs = [i * 0.5 for i in range(41)]
    cells = [CellReference(ix=i, iy=2, cls="straight", theta_rad=0.0, kappa_1pm=0.0, z=[0.0] * 5, support=1.0)
             for i in range(20)]
    return Mission(mission_id="m1", map_hash="test", goal_x_m=20.0, goal_y_m=2.5, cell_m=1.0, origin_x_m=0.0,
                   origin_y_m=0.0, route_x_m=xs, route_y_m=[2.5] * len(xs), route_theta_rad=[0.0] * len(xs),
                   route_kappa_1pm=[0.0] * len(xs), cells=cells)


def test_the_driver_applies_the_controllers_torque(humanav_start, humanav_bus, tmp_path):
    device = tmp_path / "motor.jsonl"
    humanav_start("motor-bridge", driver=FileDriver, settings={"motor.hardware_device": str(device)})
    humanav_start("controller")
    keys = humanav_bus.keys
    steering = humanav_bus.collect(keys.steering, SteeringCommand)
    states = humanav_bus.collect(keys.motor_state, MotorState)
    steering.wait_for(timeout=5)  # the controller's idle commands reach us: so do our inputs reach it
    humanav_bus.publish(keys.mission, corridor_mission())

    # the walker heads 0.5 rad right of the route, the classifier unsure: the controller steers it back
    def guided():
        cmds = {c.seq: c for c in steering.messages if c.mode == "guiding" and c.torque_left_nm > 1.0}
        return next((s for s in reversed(states.messages) if s.state == "ok" and s.last_command_seq in cmds), None)

    seq, state = 0, None
    while state is None:
        humanav_bus.publish(keys.pose, Pose(seq=seq, x_m=3.0, y_m=2.5, theta_rad=-0.5, v_mps=0.6, odom_seq=seq))
        humanav_bus.publish(keys.confidence, Confidence(seq=seq, p_left=0.45, p_right=0.45, p_straight=0.1, latent=[0.0] * 5))
        seq += 1
        assert seq < 500, f"no guiding torque applied after {seq} poses; {states.describe()}; {steering.describe()}"
        time.sleep(0.02)  # 50 poses a second, as the localiser sends them
        state = guided()
    cmd = next(c for c in steering.messages if c.seq == state.last_command_seq)
    limit = 8.0  # motor.torque_limit_nm
    want = (max(-limit, min(limit, cmd.torque_left_nm)), max(-limit, min(limit, cmd.torque_right_nm)))
    assert (state.applied_left_nm, state.applied_right_nm) == want
    assert want in applied(device)
