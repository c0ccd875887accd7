from lgr_ros2_bridge.cli import main

main()
