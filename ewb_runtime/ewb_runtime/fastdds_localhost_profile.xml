<?xml version="1.0" encoding="UTF-8"?>
<!--
  The suite's profile under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (the tests, make demo, the
  benches). ewb_runtime.middleware.choose_middleware sets it, with the range SYSTEM_DEFAULT,
  when the user has set no profile of their own: under LOCALHOST rmw_fastrtps (Jazzy,
  participant.cpp) replaces every transport of a profile with its own pair, a default
  shared-memory transport and UDPv4, so a deeper shared-memory port can only be had by
  building that pair here; and SYSTEM_DEFAULT is the range under which rmw adds nothing (under
  SUBNET it adds the multicast group as an initial peer, and the announcements left the host).

  What LOCALHOST means is kept: no multicast (a unicast metatraffic locator stops Fast DDS from
  creating its default multicast one, and the only initial peers are these), the initial peer
  127.0.0.1 and the user's ROS_STATIC_PEERS (choose_middleware writes a copy with them added),
  UDPv4 without a whitelist and 32 initial peer ports, as rmw has them. A participant of this
  profile and a stock LOCALHOST one find each other and exchange data both ways, and none of
  its packets leaves on another interface than loopback (both tested).

  What differs: a shared-memory port holds 8192 samples (Fast DDS: 512). Measured with
  bench_recorder.py's recorder at 80 k msg/s asked, 2 runs each, each variant in a domain of its
  own with no port files left over (2026-12-14): rmw's LOCALHOST pair lost 40-50 % of the
  stream in 2 of 2 runs (the publisher fell to 47-48 k msg/s); this profile with a 512-sample
  port (and a 2 MiB segment) in 1 of 2; with 8192 samples, the segment at its default 512 KiB
  or at 2 MiB, 0 of 4, 65-80 k msg/s sent. With 512 a reader whose receive thread is not run for
  ~7 ms at 80 k msg/s overflows its port; every sample lost is then repaired from the writer's
  history, repairs cost both ends 2-3x the CPU per sample and the pair does not recover within
  the run. 8192 samples are 0.1 s at 80 k msg/s and 8 s of one corner's encoder. A port file is
  206 KB instead of 52 KB (Fast DDS writes the whole file at creation).

  A port file outlives a killed process and is opened again as it is, at the depth it was made
  with: ewb_runtime.shm_ports removes this domain's stale ones first (see there).

  The timings are those of fastdds_profile.xml (its comment says what was measured).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ewb_shm_deep</transport_id>
      <type>SHM</type>
      <port_queue_capacity>8192</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ewb_udpv4</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ewb_participant_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ewb_shm_deep</transport_id>
        <transport_id>ewb_udpv4</transport_id>
      </userTransports>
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
