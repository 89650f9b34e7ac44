"""The regression that makes a recording worth having: record a simulated mission through the real stack
(recorder on), replay its inputs (odometry, wheels, markers, the initial pose, the mission) at rate 1 with
``humanav replay`` into fresh localiser, reconstructor, classifier and controller processes, and compare
what they publish with what the recorded run published, sample by sample (matched by ``odom_seq``).

Tolerances, and why:
- poses: ≥ 98 % of the samples matched (by ``odom_seq``) and those within 1e-4 m / rad. The localiser is a
  function of the samples it receives, in order, and the replay delivers the recorded samples in the
  recorded order (one session, log-time order); the recording's initial pose and mission arrive while the
  walker stands still, so where exactly they fall between odometry samples cannot matter. What can:
  control traffic uses DROP congestion control, so a sample the recorder got may have been dropped on its
  way to the original localiser (which folded its travel into the next sample's encoder ticks): a few
  poses of the run have no twin, or differ in the 6th decimal. Measured (6 runs): identical, or ≤ 17 of
  ~1500 unmatched and ≤ 8.4e-6 m.
- confidences: ≥ 95 % matched by the arc length of their window's end (within 5 cm; a dropped pose changes
  which later pose completes a window, not the path), probabilities within 0.01 at p99 and the same most
  probable class for ≥ 95 %. Measured: every one matched at the same arc length, ≤ 1.7e-6 apart.
- steering: p99 ≤ 0.05 N·m and max ≤ 0.5 N·m per wheel, the guidance mode the same for ≥ 99 % of the
  samples, ≥ 98 % of the samples matched. The controller steps on each pose with the latest wheel state
  and confidence that have *arrived*, and its damping term uses the wall-clock time between its steps:
  both depend on process scheduling, on this 2-core machine as on the walker. 0.05 N·m is a tenth of the
  perception threshold (``sim.perception_threshold_nm`` = 0.5 N·m), so a replay never disagrees with the
  run about whether the person felt the guidance; no single sample may differ by the threshold itself.
  Measured: p99 ≤ 0.0008 N·m, max ≤ 0.011 N·m, modes ≥ 99.9 %.
"""

from __future__ import annotations

import pytest

from services.reliability.recording import compare, record_run, recorded_outputs, replay_run
from shared.bus.mcap_io import load_recording

pytestmark = [pytest.mark.integration, pytest.mark.slow]
CONF_P99 = 0.01


def test_replaying_a_recorded_run_reproduces_poses_confidences_and_steering(tmp_path):
    recording = record_run(tmp_path, walk_to_x=8.0, log_dir=tmp_path / "logs-record")
    info, msgs = load_recording(recording)
    topics = {m.key.split("/", 2)[2] for m in msgs}
    assert info.complete and {"odometry", "wheels", "pose/initial", "mission", "pose", "confidence", "steering"} <= topics
    recorded = recorded_outputs(recording)
    replayed, summary = replay_run(recording, log_dir=tmp_path / "logs-replay")
    assert summary["sent"] > 1000 and "steering (never replayed)" in summary["skipped"]
    res = compare(recorded, replayed)
    p = res["pose"]
    assert p["recorded"] > 500 and p["matched"] >= 0.98 * min(p["recorded"], p["replayed"]) and p["max"] <= 1e-4, res
    c = res["confidence"]
    assert c["recorded"] > 10 and c["matched"] >= 0.95 * min(c["recorded"], c["replayed"]), res
    assert c["p99"] <= CONF_P99 and c["class_agreement"] >= 0.95, res
    s = res["steering"]
    assert s["matched"] >= 0.98 * min(s["recorded"], s["replayed"]), s
    assert s["p99"] <= 0.05 and s["max"] <= 0.5 and s["mode_agreement"] >= 0.99, res
    print(res)  # the measured agreement (pytest -s)
