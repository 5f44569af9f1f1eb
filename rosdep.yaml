# rosdep keys of the PyPI-only dependencies of maryland_sim (package.xml), for `rosdep install`.
# Add this file as a custom source (README, "In a ROS 2 workspace"):
#   echo "yaml file://$PWD/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-maryland.list
#   rosdep update
# Every other key of package.xml is a standard rosdep key (rosdistro's base.yaml, python.yaml) or
# a ROS package. The versions the project is tested with are pinned in requirements/python.txt.

# NSGA-II tuning
python3-pymoo-pip:
  debian:
    pip:
      packages: ["pymoo"]
  ubuntu:
    pip:
      packages: ["pymoo"]
# bag reading without ROS
python3-rosbags-pip:
  debian:
    pip:
      packages: ["rosbags"]
  ubuntu:
    pip:
      packages: ["rosbags"]
# the bag writer and the indexed mcap reader
python3-mcap-pip:
  debian:
    pip:
      packages: ["mcap"]
  ubuntu:
    pip:
      packages: ["mcap"]
# the compiled kernels
python3-numba-pip:
  debian:
    pip:
      packages: ["numba"]
  ubuntu:
    pip:
      packages: ["numba"]
# tuning on a dask cluster (imports distributed)
python3-dask-distributed-pip:
  debian:
    pip:
      packages: ["dask[distributed]"]
  ubuntu:
    pip:
      packages: ["dask[distributed]"]
# `maryland view` (imports rerun)
python3-rerun-sdk-pip:
  debian:
    pip:
      packages: ["rerun-sdk"]
  ubuntu:
    pip:
      packages: ["rerun-sdk"]
# tests: an independent bag reader (imports mcap_ros2)
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: ["mcap-ros2-support"]
  ubuntu:
    pip:
      packages: ["mcap-ros2-support"]
# tests: the fuzzy-logic oracle (imports skfuzzy)
python3-scikit-fuzzy-pip:
  debian:
    pip:
      packages: ["scikit-fuzzy"]
  ubuntu:
    pip:
      packages: ["scikit-fuzzy"]
