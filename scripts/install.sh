#!/usr/bin/env bash
# Install everything costmap_learning and its tests need on Debian 12, into ./.venv.
#
# - Debian's ROS 1 packages (ros_comm 1.15) for /usr/bin/python3, used by the ROS node and its tests, and
#   what a catkin workspace build of this package needs (catkin, the genpy/genlisp/gencpp generators, the
#   geometry_msgs .msg files, a C++ compiler for catkin's top-level CMake project), rospack and rosrun;
# - a virtual environment made from /usr/bin/python3 with --system-site-packages, so it sees rospy, with
#   the package installed editable plus its test tools;
# - .venv/bin/rosservice and .venv/bin/rossrv: ROS's tools run with the venv's Python, which imports
#   costmap_learning.srv, so that they work from any directory (and as plain `rosservice` once the venv is
#   activated).
# Safe to run again; it only adds what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

APT_PACKAGES=(
  python3 python3-venv python3-pip
  ros-core python3-rospy python3-rosservice python3-genpy python3-roslaunch
  python3-geometry-msgs python3-std-msgs python3-nav-msgs python3-visualization-msgs
  catkin ros-message-generation python3-genlisp python3-gencpp ros-geometry-msgs ros-std-msgs
  rospack-tools rosbash make g++
  python3-tf2-ros tf2-tools
  postgresql chromium
)
missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "installing Debian packages: ${missing[*]}"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

if [ ! -x .venv/bin/python ]; then
  /usr/bin/python3 -m venv --system-site-packages .venv
fi
.venv/bin/python -m pip install -q --upgrade "pip>=23"
.venv/bin/python -m pip install -q -e ".[test]"

for tool in rosservice rossrv; do
  wrapper=".venv/bin/$tool"
  content="#!/bin/sh
# Written by scripts/install.sh: ROS's $tool with this virtual environment's Python, which imports
# costmap_learning.srv. Works from any directory.
exec \"\$(dirname \"\$(readlink -f \"\$0\")\")/python\" /usr/bin/$tool \"\$@\"
"
  if [ ! -f "$wrapper" ] || [ "$(cat "$wrapper")" != "${content%$'\n'}" ]; then
    printf '%s' "$content" > "$wrapper"
    chmod +x "$wrapper"
  fi
done
# Debian's /usr/bin/python3 runs rossrv and rosservice: a .pth file in its site directory lets it import
# costmap_learning.srv from this checkout (the package imports its numpy-using parts only on use), so that
# `rossrv md5 costmap_learning/GetCostmap` works with the system Python once the repository is on
# ROS_PACKAGE_PATH. The last checkout installed wins.
site_dir="$(/usr/bin/python3 -c 'import site; print(site.getsitepackages()[0])')"
pth="$site_dir/costmap_learning_ros.pth"
if [ "$(cat "$pth" 2>/dev/null)" != "$(pwd)/src" ]; then
  $SUDO mkdir -p "$site_dir"
  echo "$(pwd)/src" | $SUDO tee "$pth" > /dev/null
fi
echo "installed into $(pwd)/.venv"
