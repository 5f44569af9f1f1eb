<?xml version="1.0" encoding="UTF-8"?>
<!-- Default Fast DDS profile of the rig (FASTDDS_DEFAULT_PROFILES_FILE): participants announce
     themselves 30 times every 100 ms when they start, so nodes that start at different moments
     match in well under a second instead of waiting for the ~3 s announcement period. -->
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
  </profiles>
</dds>
