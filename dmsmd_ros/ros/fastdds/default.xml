<?xml version="1.0" encoding="UTF-8" ?>
<!--
  dmsmd_ros: the Fast DDS profile every dmsmd_ros executable and the in-process drivers load by
  default (docs/failures.md, "Oversized messages"); one you set yourself with
  FASTRTPS_DEFAULT_PROFILES_FILE (or a DEFAULT_FASTRTPS_PROFILES.xml in the working directory) is
  used instead, and the process says so in one log line.

  A reliable writer repairs a lost sample when a heartbeat makes the reader ask for it again.
  Fast DDS' default heartbeat period is 3 s: a burst of large messages on one topic of an agent
  (a flood of fragments through the agent's receive queue) costs the agent some of its genuine
  neighbours' messages, each repaired only seconds later, after the agent's `timeout` (2 s) has
  made it step without them.  With a period of 0.1 s a lost message is asked for again within a
  tenth of a second (benchmarks/robustness.md).  The writers send heartbeats only while a
  sample is unacknowledged, so the cost in genuine traffic is small.

  Nothing else differs from rmw_fastrtps' defaults (rmw_fastrtps still sets its own memory
  policy and publication mode, as RMW_FASTRTPS_USE_QOS_FROM_XML is not set).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="dmsmd_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
