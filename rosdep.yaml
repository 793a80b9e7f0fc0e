# rosdep keys of package.xml that the public rosdep database (ros/rosdistro rosdep/python.yaml)
# does not have: PyPI packages, installed with pip. Register once, then `rosdep update`:
#   echo "yaml file://$PWD/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-attitude-estimator.list
python3-rosbags-pip:
  debian: {pip: {packages: [rosbags]}}
  ubuntu: {pip: {packages: [rosbags]}}
python3-pyulog-pip:
  debian: {pip: {packages: [pyulog]}}
  ubuntu: {pip: {packages: [pyulog]}}
python3-mcap-pip:
  debian: {pip: {packages: [mcap]}}
  ubuntu: {pip: {packages: [mcap]}}
python3-vqf-pip:
  debian: {pip: {packages: [vqf]}}
  ubuntu: {pip: {packages: [vqf]}}
python3-imufusion-pip:
  debian: {pip: {packages: [imufusion]}}
  ubuntu: {pip: {packages: [imufusion]}}
python3-ahrs-pip:
  debian: {pip: {packages: [ahrs]}}
  ubuntu: {pip: {packages: [ahrs]}}
