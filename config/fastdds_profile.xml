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
     - DDS is on loopback only, by this profile alone: the UDPv4 transport is restricted to
       127.0.0.1 (Fast DDS's own transports are off), the discovery locators are 127.0.0.1
       unicast ones, so no multicast socket is opened, and a participant finds the
       others by their ports on 127.0.0.1 (initial peers: participant ids 0..63 of the domain);
       shared memory carries the data between processes as it did. So every UDP socket of a
       rig process is bound to 127.0.0.1 (test/graph/test_loopback.py). Leave
       ROS_AUTOMATIC_DISCOVERY_RANGE unset: with LOCALHOST, rmw_fastrtps adds a UDPv4
       transport of its own, with sockets on 0.0.0.0 and every interface's address (a node
       warns about it, as about an empty FASTDDS_DEFAULT_PROFILES_FILE). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>maryland_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>64</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>maryland_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="maryland_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>maryland_shm</transport_id>
          <transport_id>maryland_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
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
