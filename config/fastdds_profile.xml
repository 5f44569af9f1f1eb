<?xml version="1.0" encoding="UTF-8"?>
<!-- Default Fast DDS profile of the rig (FASTDDS_DEFAULT_PROFILES_FILE).
     - participants announce themselves 30 times every 100 ms when they start, so nodes that
       start at different moments match in well under a second instead of waiting for the ~3 s
       announcement period;
     - a participant announces itself every second and is taken for gone 4 s after its last
       announcement (Fast DDS: every 3 s, gone after 20 s): a killed node leaves the graph, and
       the nodes that wait for it say so, within seconds;
     - reliable writers send a heartbeat every 20 ms instead of 3 s: readers acknowledge when a
       heartbeat asks, and the simulator's `sync_every` (which keeps a recorder in step) waits
       for those acknowledgements;
     - DDS listens on loopback only: the UDPv4 transport is restricted to 127.0.0.1, so every
       socket a participant receives on is bound there. With ROS_AUTOMATIC_DISCOVERY_RANGE=
       LOCALHOST, rmw_fastrtps adds shared memory and a UDPv4 transport of its own, whose
       sockets only send (to the 127.0.0.1 peers): test/graph/test_loopback.py lists them. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>maryland_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="maryland_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>maryland_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <leaseDuration>
              <sec>4</sec>
            </leaseDuration>
            <leaseAnnouncement>
              <sec>1</sec>
            </leaseAnnouncement>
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
