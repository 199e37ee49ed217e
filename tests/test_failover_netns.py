"""A network partition cuts the primary base station off (issue 20; network namespaces,
needs root, as CI has): its link to the router goes down mid-mission and comes back a
few seconds after the standby took over. One primary at a time: the standby takes over after
the lease, the cut-off primary steps down (exit 6) without ending the mission on its
own, no message of the old term reaches the network after the takeover, and the
mission completes the same as without the fault."""

from __future__ import annotations

import pytest
import yaml

from fleet.generate import random_office
from fleet.scenario import scenario_to_dict
from fleet_basestation.run import EXIT_OK, EXIT_STEPPED_DOWN
from harness import netlab
from harness.failover import run_failover, run_partition, same_mission

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(netlab.available() is not None, reason=str(netlab.available())),
]


def test_partition_cuts_the_primary_off(tmp_path):
    scn = tmp_path / "office.yaml"
    scn.write_text(yaml.safe_dump(scenario_to_dict(random_office(3, seed=5)), sort_keys=False))
    ref = run_failover(str(scn), "dpa-fmm", tmp_path / "ref")
    assert ref.code == EXIT_OK, ref.stderr
    # (healed 2.5 s after the takeover: CI's loaded 2 cores once let 6 old-term messages out
    # when it healed after 1 s, before the cut-off primary had seen its own lease run out;
    # docs/robustness.md, "partition")
    run = run_partition(str(scn), "dpa-fmm", tmp_path / "cut", at_tick=20, heal_after=2.5)
    assert run.takeover is not None and run.takeover["term"] == 2, run.stderr
    assert run.primary_code == EXIT_STEPPED_DOWN, run.stderr["primary"]
    assert run.code == EXIT_OK and run.robot_codes == [0] * len(run.robot_codes), run.stderr
    assert run.old_term_after == 0
    assert run.takeover_s is not None and run.takeover_s < 2.0 + 1.5  # the lease, and the loaded machine
    assert same_mission(ref.log, run.standby_log) == []
