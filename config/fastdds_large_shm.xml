<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for large images between processes on one host.

  The default shared-memory segment (512 KB) is smaller than one 640x480 bgr8 frame, so such
  frames travel as fragmented UDP, where best-effort delivery loses most of them. This profile
  gives each participant a 32 MB shared-memory segment (plus UDP for other hosts).
  It must be set on BOTH sides (camera driver and stabilizer, and every subscriber):
    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix stabilizer_ros)/share/stabilizer_ros/config/fastdds_large_shm.xml
    export RMW_FASTRTPS_USE_QOS_FROM_XML=0
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>large_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <maxMessageSize>33554432</maxMessageSize>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="large_shm_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>large_shm</transport_id>
        <transport_id>udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
