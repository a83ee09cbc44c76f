<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS profile of `monsterpp ros2` and `monsterpp ros2-play` (used unless FASTDDS_DEFAULT_PROFILES_FILE
     names another). Camera images are larger than Fast DDS's default 0.5 MB shared-memory segment; sent best
     effort (sensor-data QoS) over UDP in fragments, an image is lost with any of its fragments. A 64 MB segment
     carries a 1280x720 rgb8 pair and a full point cloud between processes of one machine; the UDP buffers
     (4 MB) serve other machines. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>monsterpp_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>monsterpp_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="monsterpp" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>monsterpp_shm</transport_id>
          <transport_id>monsterpp_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
