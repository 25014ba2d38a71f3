<?xml version="1.0" encoding="UTF-8" ?>
<!-- pcatmd node processes (Fast DDS 2.14, the Jazzy default RMW). Used only where the user has not
     set FASTRTPS_DEFAULT_PROFILES_FILE (pcatmd_control.nodes.spin.use_fast_discovery).

     1. Announce this participant every 0.1 s instead of every 3 s. With
        ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST discovery is unicast, and a participant that joins
        (a restarted controller) learns of the running ones only from their next periodic
        announcement: 0-3 s of waiting by default, 0-0.1 s with this (bare rclpy, a reader
        restarted next to a running writer: reader built -> matched 0.003-0.13 s, against
        0.003-0.25 s with 0.25 s). The cost is ~10 small UDP packets per second per participant
        and peer port on loopback.

     2. Reliable writers send a heartbeat every 0.1 s instead of 3 s: a reader that joins late
        (volatile) delivers nothing until the writer's first heartbeat tells it where the history
        starts; with depth-1000 histories the piggy-backed heartbeats are rare too.

     3. User data (the topics) over UDP on 127.0.0.1 only, not shared memory (SHM). For LOCALHOST
        rmw_fastrtps replaces the transports of any profile with an SHM and a UDPv4 transport
        (rmw_fastrtps_shared_cpp/src/participant.cpp, jazzy), and an endpoint with no locators of
        its own is reached at the participant's default unicast locators: SHM first when both
        sides are on one host. A participant killed with SIGKILL leaves its SHM ports behind, and
        a process started right after it (the restarted controller) gets the same participant id,
        hence the same ports. The running writers keep the old port open and push into it (the
        killed reader stays matched for its lease); the new process reset the "zombie" port when
        it opened it, so nothing reaches it until each writer's SHM watchdog has seen a listener
        frozen for healthy_check_timeout_ms (1000 ms, rmw's descriptor; not settable here) and
        regenerates the port (Fast DDS SharedMemGlobal.hpp / SharedMemManager.hpp, v2.14.5:
        WatchTask::run, Port::try_push -> regenerate_port). Opening a new port also runs a health
        check in the sending thread that may sleep port_wait_timeout_ms = 333 ms even on a healthy
        port (https://github.com/eProsima/Fast-DDS/issues/6535; docs: the SHM transport's healthy_check_timeout_ms).
        Measured with bare rclpy (200 Hz reliable publisher, a reader SIGKILLed and restarted
        0.5 s later): first sample 1.2-3.3 s after the restarted reader matched over SHM, shorter
        leases and heartbeats did not change it; 0.00-0.04 s with this locator. A port of zero in
        a UDP locator means the well-known port of this participant id (Fast DDS docs, listening
        locators); discovery (metatraffic) is already UDP only: rmw sets its unicast locator. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="pcatmd_participant" is_default_profile="true">
    <rtps>
      <defaultUnicastLocatorList>
        <locator>
          <udpv4>
            <address>127.0.0.1</address>
          </udpv4>
        </locator>
      </defaultUnicastLocatorList>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>10</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>100000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="pcatmd_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
