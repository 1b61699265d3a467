std_msgs/Header header
RobosensePacket[] packets
