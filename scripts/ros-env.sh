# Source me: keeps DDS on loopback, on a domain of this run's own (see DEVELOPERS notes).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( 10 + $$ % 200 ))}
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_LOG_DIR=${ROS_LOG_DIR:-$(mktemp -d -t imu_position_roslog.XXXXXX)}
unset ROS_LOCALHOST_ONLY
