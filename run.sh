#!/usr/bin/env bash
# The main job: train the agent through the ROS graph (sim_node, monitor_node, agent_node and the
# recorder, each its own process). Installs what is missing on first use. ./run.sh --help
set -euo pipefail
cd "$(dirname "$0")"
# shellcheck disable=SC1091
source scripts/setup_env.sh
sapi_setup
exec "ros_ws/install/sapientino_launch/lib/sapientino_launch/train" "$@"
