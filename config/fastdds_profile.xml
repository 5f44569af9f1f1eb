<?xml version="1.0" encoding="UTF-8"?>
<!-- Default Fast DDS profile of the rig (FASTDDS_DEFAULT_PROFILES_FILE).
     - participants announce themselves 30 times every 100 ms when they start, so nodes that
       start at different moments match in well under a second instead of waiting for the ~3 s
       announcement period;
     - reliable writers send a heartbeat every 20 ms instead of 3 s: readers acknowledge when a
       heartbeat asks, and the simulator's `sync_every` (which keeps a recorder in step) waits
       for those acknowledgements. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="maryland_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period>
                <sec>0</sec>
                <nanosec>100000000</nanosec>
              </period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="maryland_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>20000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
