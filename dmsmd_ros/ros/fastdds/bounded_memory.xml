<?xml version="1.0" encoding="UTF-8" ?>
<!--
  dmsmd_ros: an opt-in Fast DDS profile for agents exposed to untrusted publishers (docs/failures.md).

  rmw_fastrtps keeps each reader-history slot at the largest sample it ever held
  (PREALLOCATED_WITH_REALLOC): after a burst of oversized messages an agent keeps that memory
  until it exits.  With DYNAMIC the memory of a sample is freed once it is taken.  It costs
  steps/s (benchmarks/robustness.md).  Use it with
    export FASTRTPS_DEFAULT_PROFILES_FILE=<share>/dmsmd_ros/fastdds/bounded_memory.xml
    export RMW_FASTRTPS_USE_QOS_FROM_XML=1
  The publication mode is set to ASYNCHRONOUS (a writer thread sends the samples), which that
  variable would otherwise replace by Fast DDS' default; rmw_fastrtps' own default in Jazzy is
  SYNCHRONOUS, and the asynchronous mode is most of what this profile costs in steps/s (measured
  in the single-process driver: the same profile with rmw_fastrtps' memory policy is as slow).
  The heartbeat period is the one of the package's
  default profile (default.xml), which this file replaces.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="dmsmd_bounded_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_writer profile_name="dmsmd_bounded_writer" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
    <qos>
      <publishMode>
        <kind>ASYNCHRONOUS</kind>
      </publishMode>
    </qos>
  </data_writer>
</profiles>
