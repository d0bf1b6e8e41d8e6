<?xml version="1.0" encoding="UTF-8"?>
<!--
  Not the suite's: the bench's UDPv4-only comparison (bench_ros.py, the echo over UDPv4). The
  timings of ewb_runtime/fastdds_profile.xml, and what ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  means - discovery on this host only - over UDPv4 on the loopback interface alone (used with
  the range SUBNET: under LOCALHOST rmw_fastrtps replaces the transports with its own pair,
  shared memory and UDPv4). Why the nodes do not run so: ewb_runtime/middleware.py.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ewb_udpv4_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ewb_participant_loopback" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>ewb_udpv4_loopback</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <metatrafficUnicastLocatorList><locator/></metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="ewb_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
