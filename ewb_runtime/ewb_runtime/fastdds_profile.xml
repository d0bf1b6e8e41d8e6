<?xml version="1.0" encoding="UTF-8"?>
<!--
  The suite's Fast DDS profile (ewb_runtime.middleware.choose_middleware sets it when the user
  has set no profile of their own). Two timings, both measured with ewb-bringup (overhead.json):

  * leaseAnnouncement 0.25 s (Fast DDS: 3 s). A participant that starts after another's five
    initial announcements is found only at the next periodic one: the connect phase of a run
    took 3.6 s, now 0.7-0.9 s.
  * heartbeatPeriod 0.1 s for every writer (Fast DDS: 3 s). A reliable reader acknowledges on
    a heartbeat, so a node's last sample (its final status) was acknowledged up to 3 s after
    it was written, and every stopping node waited that long in its flush: 3.1 s of stop,
    now 0.1 s. Repairs of lost samples are requested sooner too.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ewb_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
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
