<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile for agno processes (set as the default profile by agno-launch and the tests,
  unless FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE is already set).

  Why: discovery announcements are best effort. With ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST a participant that
  starts after the others often has all 5 default initial announcements (100 ms apart) missed and is found only
  by the next periodic announcement, 3 s later (measured here: 6 of 8 trials of "7 running + 1 late" took
  3.1-3.5 s instead of 0.3-1.0 s; with this profile 8 of 8 took 0.3-1.1 s). That delay made the simulator's
  first samples miss nodes. 20 initial announcements and a 0.5 s period close the gap. Only timing changes:
  rmw_fastrtps still sets the transports and peers of the discovery range (loopback only for LOCALHOST).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="agno_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
