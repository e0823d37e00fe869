<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS settings for a ROS graph spread over lossy links (Wi-Fi, a congested LAN): point
  FASTRTPS_DEFAULT_PROFILES_FILE at this file on every host (the name Fast DDS 2.x, ROS 2
  Jazzy's, reads; Fast DDS 3.x reads FASTDDS_DEFAULT_PROFILES_FILE: set both).

  - UDP datagrams below the Ethernet MTU: a 64 KB datagram is cut into ~45 IP fragments and lost
    whole when any one is; at 5% frame loss nine in ten would be. Below the MTU a lost frame
    costs one DDS fragment, which the reliable protocol resends alone.
  - Heartbeats every 100 ms instead of 3 s: a reliable reader learns of a lost sample (and asks
    for it again) within one heartbeat, which bounds the stall of a lockstep graph per loss.
  - Socket buffers of 4 MB (the usual net.core.rmem_max and wmem_max of Linux; larger values
    are cut to those): a model update arrives as a burst of hundreds of datagrams, and the
    default 212 KB receive buffer drops the tail of every burst.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_below_mtu</transport_id>
        <type>UDPv4</type>
        <maxMessageSize>1400</maxMessageSize>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="lossy_links_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>udp_below_mtu</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="lossy_links_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>100000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
