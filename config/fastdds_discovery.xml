<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS discovery for a node set on one host (scripts/ros_env.sh and the
  pytest plugin name it in FASTRTPS_DEFAULT_PROFILES_FILE unless one is set).

  With the defaults a participant that misses another's first announcements
  (five, 100 ms apart, often sent before the other has opened its ports when
  processes start together) finds it only at the next periodic one, 3 s
  later.  bench/node_set_start.py: a node set is heard ready in 3.8 s
  (median of 5) with Fast DDS's defaults, 2.5 s with these.  Only discovery
  changes; the topics' QoS are the nodes' own.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="pkm_control_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
