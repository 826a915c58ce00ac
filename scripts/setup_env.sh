# Sourced by run.sh, test.sh and ros2run: make the environment ready, then activate it.
#   1. check the platform the ROS 2 Jazzy wheels are built for (CPython 3.11, x86_64 Linux);
#   2. create .venv and install requirements.txt when it is missing or the pins changed;
#   3. build src/* with colcon into ros_ws/ when any package file changed;
#   4. activate the venv and the workspace overlay.
# A second call with nothing changed only compares two hashes and sources the overlay.

_sapi_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

_sapi_fail() { echo "setup: $*" >&2; return 1; }

_sapi_check_platform() {
  if [ "$(uname -s)" != "Linux" ] || [ "$(uname -m)" != "x86_64" ]; then
    _sapi_fail "the ROS 2 Jazzy wheels from PyPI exist only for x86_64 Linux; this is $(uname -s) $(uname -m)."
    return 1
  fi
  SAPI_PYTHON="${SAPI_PYTHON:-$(command -v python3.11 || true)}"
  if [ -z "$SAPI_PYTHON" ]; then
    _sapi_fail "python3.11 not found. The ROS 2 Jazzy wheels are built for CPython 3.11 only: install python3.11 (e.g. 'apt-get install python3.11 python3.11-venv') or set SAPI_PYTHON=/path/to/python3.11."
    return 1
  fi
  local ver
  ver="$("$SAPI_PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
  if [ "$ver" != "3.11" ]; then
    _sapi_fail "$SAPI_PYTHON is Python $ver; the ROS 2 Jazzy wheels need CPython 3.11."
    return 1
  fi
}

_sapi_hash() { cat "$@" 2>/dev/null | sha256sum | cut -d' ' -f1; }

_sapi_install_venv() {
  local venv="$_sapi_root/.venv" want have
  want="$(_sapi_hash "$_sapi_root/requirements.txt")"
  have="$(cat "$venv/.requirements.sha256" 2>/dev/null || true)"
  if [ -x "$venv/bin/python" ] && [ "$want" = "$have" ]; then
    return 0
  fi
  echo "setup: installing Python dependencies into .venv (first run downloads ~5 GB: torch brings CUDA libraries; pip keeps its cache)" >&2
  [ -x "$venv/bin/python" ] || "$SAPI_PYTHON" -m venv "$venv" || return 1
  "$venv/bin/python" -m pip install --disable-pip-version-check -q -r "$_sapi_root/requirements.txt" || {
    _sapi_fail "pip install -r requirements.txt failed (see above)."; return 1; }
  echo "$want" > "$venv/.requirements.sha256"
}

_sapi_build_ws() {
  local ws="$_sapi_root/ros_ws" want have
  # --symlink-install links each package's Python directory into the workspace, so edits to
  # modules are live; only the package manifests (entry points, data files) need a rebuild.
  want="$(cd "$_sapi_root" && find src -type f \( -name setup.py -o -name setup.cfg -o -name package.xml -o -path '*/resource/*' \) | LC_ALL=C sort | xargs sha256sum | sha256sum | cut -d' ' -f1)"
  have="$(cat "$ws/install/.src.sha256" 2>/dev/null || true)"
  if [ -f "$ws/install/local_setup.sh" ] && [ "$want" = "$have" ]; then
    return 0
  fi
  echo "setup: building src/* with colcon into ros_ws/" >&2
  (cd "$ws" && "$_sapi_root/.venv/bin/colcon" --log-base log build --base-paths "$_sapi_root/src" \
      --build-base build --install-base install --symlink-install >/dev/null 2>"$ws/colcon.err") || {
    cat "$ws/colcon.err" >&2; _sapi_fail "colcon build failed (log in ros_ws/log/latest_build)."; return 1; }
  echo "$want" > "$ws/install/.src.sha256"
}

sapi_setup() {
  _sapi_check_platform || return 1
  _sapi_install_venv || return 1
  # shellcheck disable=SC1091
  source "$_sapi_root/.venv/bin/activate"
  _sapi_build_ws || return 1
  # colcon's setup scripts reference unset variables; source them without nounset.
  local had_u=0; case $- in *u*) had_u=1; set +u;; esac
  # shellcheck disable=SC1091
  COLCON_CURRENT_PREFIX="$_sapi_root/ros_ws/install" . "$_sapi_root/ros_ws/install/local_setup.sh"
  [ "$had_u" = 1 ] && set -u
  # The ROS wheels live in the venv prefix: add it so ament_index finds their share/ (message
  # definitions, used by the recorder).
  export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV"
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  export SAPI_ROOT="$_sapi_root"
  return 0
}
