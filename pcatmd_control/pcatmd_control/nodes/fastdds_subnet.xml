<?xml version="1.0" encoding="UTF-8" ?>
<!-- pcatmd node processes on several hosts (PCATMD_NETWORK=subnet, `pcatmd experiment --network
     subnet`; pcatmd_control.graph.network). With ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET rmw_fastrtps keeps
     the transports of this profile and discovery is multicast on the subnet.

     1. and 2. as fastdds_discovery.xml: announcements and reliable heartbeats every 0.1 s, so a
        node set that joins is matched and served at once.

     3. User data over UDPv4 only, on every interface (no locator list: Fast DDS announces one
        unicast locator per interface address), so a reader on another host is reached. Shared
        memory is left out for the reason fastdds_discovery.xml gives (a restarted reader on the
        same host gets nothing until the writers' shared-memory watchdog regenerates its port). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>pcatmd_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="pcatmd_participant_subnet" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>pcatmd_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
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
