"""Motor-bridge driver registry (services/motor_bridge/drivers.py): registration is one-way — the registry
knows nothing of the simulators until services/motor_bridge/sim_driver.py registers ``sim``."""

import subprocess
import sys

from tests.factories import REPO

PROBE = """
import sys
from services.motor_bridge import drivers
from shared.settings import load_settings

assert "services.motor_bridge.sim_driver" not in sys.modules
assert sorted(drivers._FACTORIES) == ["hardware", "null"]
try:
    drivers.make_driver(load_settings(motor={"driver": "sim"}))
except ValueError as exc:
    assert "sim_driver registers 'sim'" in str(exc), exc
else:
    raise AssertionError("sim built without the simulators")
import services.motor_bridge.sim_driver as sd
assert type(drivers.make_driver(load_settings(motor={"driver": "sim"}))) is sd.KinematicSimDriver
assert type(drivers.make_driver(load_settings(motor={"driver": "null"}))) is drivers.NullDriver
print("ok")
"""


def test_the_registry_does_not_import_the_simulators_and_sim_driver_registers_itself():
    p = subprocess.run([sys.executable, "-c", PROBE], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == "ok", p.stderr[-2000:]
