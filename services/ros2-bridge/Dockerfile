# LGR ROS 2 bridge. Build from the repository root:
#   docker build -f services/ros2-bridge/Dockerfile -t lgr-ros2-bridge .
# No ROS inside: Zenoh, rosbags' CDR and typestores. Run it with the robot's router reachable:
#   docker run --network host -e LGR_ROS2_CONNECT=tcp/<robot>:7447 lgr-ros2-bridge
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app
COPY libs/lgr-common libs/lgr-common
COPY libs/lgr-cli libs/lgr-cli
COPY services/ros2-bridge services/ros2-bridge
RUN pip install ./libs/lgr-common ./libs/lgr-cli ./services/ros2-bridge

RUN useradd --create-home --uid 10001 lgr
USER lgr

HEALTHCHECK --interval=10s --timeout=10s --start-period=30s --retries=3 \
    CMD ["lgr", "status", "--service", "ros2-bridge", "--here", "--wait", "5"]
CMD ["lgr", "ros2-bridge"]
