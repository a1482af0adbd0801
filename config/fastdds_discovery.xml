<?xml version="1.0" encoding="UTF-8" ?>
<!-- The Fast DDS participant profile `fblin run` gives its nodes (unless FASTRTPS_DEFAULT_PROFILES_FILE
     or FASTDDS_DEFAULT_PROFILES_FILE is set): faster discovery of a participant that starts late.
     Fast DDS announces a new participant 5 times 100 ms apart, then every 3 s; on a loaded machine
     the first announcements were often not answered and a sim joined a running controller only at
     a periodic one, 1.0-2.5 s after it started (6 of 8 runs; issue 17). 20 announcements 50 ms apart
     and one every second: 7 of 8 runs joined within 0.3 s, the slowest in 0.65 s. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="fblin_fast_join" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
