"""Session-wide test environment. Runs before any test module (and so before anything imports rclpy).

* DDS discovery is confined to this machine (forced, whatever the caller's environment says).
* Each pytest session gets its own ROS_DOMAIN_ID so concurrent sessions on one machine never see
  each other's nodes: ``1 + pid % 101`` (1..101 keeps Fast DDS' default ports clear of the
  Linux ephemeral range), or AGNO_TEST_DOMAIN_ID when set explicitly.
* Fast DDS uses agno's participant profile (agno_sim_node/config/fastdds_discovery.xml: more and faster
  discovery announcements, so a participant started late is found in ~1 s, not 3 s), unless one is set.
* Matplotlib renders off-screen.

Subprocesses started by tests inherit all of this through os.environ.
"""

import os

from agno_sim_node.launcher import dds_profile  # no rclpy import: DDS settings are still free to change


def _session_domain_id() -> int:
    override = os.environ.get("AGNO_TEST_DOMAIN_ID", "").strip()
    if override:
        domain = int(override)
        if not 0 <= domain <= 232:
            raise ValueError(f"AGNO_TEST_DOMAIN_ID={override} is outside the DDS domain range 0..232")
        return domain
    return 1 + os.getpid() % 101


os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(_session_domain_id())
os.environ["MPLBACKEND"] = "Agg"
os.environ.update(dds_profile(os.environ))
