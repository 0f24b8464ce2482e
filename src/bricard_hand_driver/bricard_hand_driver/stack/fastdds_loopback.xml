<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (2.x) for a simulated hand and its clients on one computer: UDPv4 on the loopback
  interface only, non-blocking sends, no shared memory.  bricard_hand_driver.stack sets
  FASTRTPS_DEFAULT_PROFILES_FILE to this file (and the discovery range to SUBNET, since under
  LOCALHOST rmw_fastrtps installs shared memory and UDP itself and no profile is read) for
  every stack the tests, the benchmarks and the demo start.  Shared memory is what breaks
  there: a SIGKILLed node leaves its segments in /dev/shm, and a node restarted after it can
  fail to hear or be heard (eProsima/Fast-DDS#5053).  Nothing leaves the computer: every
  socket is bound to 127.0.0.1, discovery's multicast included.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>loopback_udp</transport_id>
      <type>UDPv4</type>
      <non_blocking_send>true</non_blocking_send>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="bricard_loopback_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>loopback_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
