<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the agvpm suite on one machine: UDPv4 on the loopback interface only,
  no shared-memory transport, no data sharing.

  Why: a process killed with SIGKILL sometimes stalls every process that was exchanging data
  with it over Fast DDS's shared-memory transport for 1.5-3 s (its segments and port locks
  are left behind), long enough for the AGV drivers' 0.5 s setpoint watchdog to stop AGVs
  that had nothing to do with the fault (test/test_faults.py). UDP has no shared state
  between the processes.

  `agvpm launch` (and the system tests) use it when ROS_AUTOMATIC_DISCOVERY_RANGE is
  LOCALHOST (env.sh's default): rmw_fastrtps_cpp replaces the transports of a profile with
  its own (UDP on 127.0.0.1 and shared memory) for that range, so the launcher runs the
  processes with the range SUBNET and ROS_STATIC_PEERS=127.0.0.1 instead; the interface
  whitelist below keeps all the traffic, discovery included, on this machine all the same.
  Opt out with AGVPM_DDS_TRANSPORT=shm (or the launcher's dds-transport option); a profile
  of your own (FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE) is left
  alone.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>agvpm_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- the loopback interface has no multicast: discovery goes to the unicast ports of
             the first participants of the domain on 127.0.0.1; more than the default 4, for
             the suite (up to 6), the recorder, a maneuver publisher, a monitor and tests -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <!-- socket buffers of 4 MiB (net.core.rmem_max / wmem_max permitting) instead of
             the system's 208 KiB: a process starved of CPU for a second finds what was sent
             meanwhile still queued, as shared memory would keep it -->
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="agvpm_udp_loopback_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <!-- announce every 1 s instead of Fast DDS's 3 s: a process that joins the
                 running suite (a player, a monitor) finds each of its processes only at that
                 process's next periodic announcement (measured: 0-3.0 s with 3 s, 0-1.0 s
                 with 1 s); tools that wait for the graph to settle wait that long. The cost
                 is one small datagram per peer and second. -->
            <leaseAnnouncement>
              <sec>1</sec>
            </leaseAnnouncement>
          </discovery_config>
        </builtin>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>agvpm_udp_loopback</transport_id>
        </userTransports>
      </rtps>
    </participant>

    <data_writer profile_name="agvpm_udp_loopback_writer" is_default_profile="true">
      <qos>
        <data_sharing>
          <kind>OFF</kind>
        </data_sharing>
      </qos>
    </data_writer>

    <data_reader profile_name="agvpm_udp_loopback_reader" is_default_profile="true">
      <qos>
        <data_sharing>
          <kind>OFF</kind>
        </data_sharing>
      </qos>
    </data_reader>
  </profiles>
</dds>
