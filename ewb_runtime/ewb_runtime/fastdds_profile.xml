<?xml version="1.0" encoding="UTF-8"?>
<!--
  The suite's Fast DDS profile (ewb_runtime.middleware.choose_middleware sets it when the user
  has set no profile of their own). Three timings, all measured with ewb-bringup (overhead.json):

  * leaseAnnouncement 0.25 s (Fast DDS: 3 s). A participant that starts after another's five
    initial announcements is found only at the next periodic one: the connect phase of a run
    took 3.6 s, now 0.7-0.9 s.
  * initialAnnouncements 20 every 50 ms (Fast DDS: 5 every 100 ms). The processes of a run
    create their participants over about 1 s on two cores, after the launcher's: with five
    initial announcements the graph was complete only after a periodic one (both CPUs idle
    for 0.25-0.3 s before it, sampled from /proc/stat). With twenty over the first second
    the early participants still announce while the last ones appear. Measured (0.2 s
    lockstep runs, 4-5 each, 2026-12-14): connect phase 0.66-0.86 s against 0.96-0.98 s;
    four corners 3.2-3.3 s against 3.6-3.9 s. Nothing changes after a participant's first
    second.
  * heartbeatPeriod 0.1 s for every writer (Fast DDS: 3 s). A reliable reader acknowledges on
    a heartbeat, so a node's last sample (its final status) was acknowledged up to 3 s after
    it was written, and every stopping node waited that long in its flush: 3.1 s of stop, now
    0.28-0.33 s. The wait is one whole period (a write restarts the writer's heartbeat timer),
    twice per run: the nodes', then the recorder's, which stops after them. 0.05 s took the
    stop to 0.15-0.23 s with lockstep as fast, but cost the realtime loop: 30 s realtime runs,
    four alternated pairs (2026-12-14), late periods 0.40-0.68 % against 0.27-0.37 % and a
    higher p99 round trip in 4 of 4 (the heartbeats and their acknowledgements wake the DDS
    threads of the loop processes). Repairs of lost samples are requested sooner too.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="ewb_participant" is_default_profile="true">
    <rtps>
      <builtin>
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
