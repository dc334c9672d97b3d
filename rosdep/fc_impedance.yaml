# rosdep keys for the Python libraries fc_impedance uses that rosdistro (rosdep/python.yaml) has no key for.
# Add this file to rosdep's sources once, then `rosdep install` resolves every key of package.xml:
#   echo "yaml file://$PWD/rosdep/fc_impedance.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-fc-impedance.list
#   rosdep update
# Each installs the PyPI package of the same name with pip (on Ubuntu Noble: PIP_BREAK_SYSTEM_PACKAGES=1 rosdep ...).
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-lz4-pip:
  debian:
    pip:
      packages: [lz4]
  ubuntu:
    pip:
      packages: [lz4]
python3-zstandard-pip:
  debian:
    pip:
      packages: [zstandard]
  ubuntu:
    pip:
      packages: [zstandard]
python3-example-robot-data-pip:
  debian:
    pip:
      packages: [example-robot-data]
  ubuntu:
    pip:
      packages: [example-robot-data]
python3-ray-pip:
  debian:
    pip:
      packages: [ray]
  ubuntu:
    pip:
      packages: [ray]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
