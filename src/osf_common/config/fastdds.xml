<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS settings for the osf-push graph (FASTRTPS_DEFAULT_PROFILES_FILE; tools/env.sh and
     run_graph set it). The 640x480 frames (0.9 MB each, three cameras plus masks per state)
     overran the default transports: over 512 KB the shared-memory segment is too small and
     samples go as UDP fragments, which the default 212 KB socket buffer drops in a burst; the
     reliable writer repairs a loss only at its next heartbeat, every 3 s, so frames arrived up
     to 3 s late. Here: a shared-memory segment that holds a whole state, UDP (discovery, other
     hosts) with 4 MB socket buffers, and a heartbeat every 100 ms. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>osf_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>osf_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="osf_push_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>osf_shm</transport_id>
          <transport_id>osf_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="osf_push_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
