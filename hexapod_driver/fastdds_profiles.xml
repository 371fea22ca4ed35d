<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profiles the project's nodes load (hexapod_driver/node_main.py, unless FASTRTPS_DEFAULT_PROFILES_FILE
  or FASTDDS_DEFAULT_PROFILES_FILE names another file). rmw_fastrtps gives every service's response writer the
  data_writer profile named "service". Before it answers, the server waits up to that writer's max_blocking_time
  for the client's response reader to be matched. Fast DDS's default of 0.1 s drops the answer of a node
  started a moment before the call ("failed to send response (timeout): client will not receive response"):
  its discovery of the client lags the client's discovery of it. Action goals and results are services too.
  A response not delivered within 60 s leaves the writer's history (lifespan; the default keeps it for
  ever); the graph shows the lifespan, so a test can see that a node loaded this file.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="service">
      <qos>
        <reliability>
          <max_blocking_time>
            <sec>3</sec>
            <nanosec>0</nanosec>
          </max_blocking_time>
        </reliability>
        <lifespan>
          <duration>
            <sec>60</sec>
            <nanosec>0</nanosec>
          </duration>
        </lifespan>
      </qos>
    </data_writer>
  </profiles>
</dds>
