#!/usr/bin/env bash
# Install omr-fw on a Raspberry Pi (Raspberry Pi OS bookworm) as the systemd service omr-fw.
#
#   sudo deploy/install.sh          # from a checkout of the project, on the Pi
#
# Idempotent: running it again upgrades the package and reinstalls the unit and network files,
# and leaves the configuration (/etc/omr-fw/robot.toml) and the tables alone. It does not edit
# /boot/firmware/config.txt (the overlay's oscillator= and interrupt= depend on the HAT: see
# deploy/config.txt.snippet) and does not start the service (the tables must be copied first).
#
#   /opt/omr-fw/venv           the virtual environment (--system-site-packages: bookworm's
#                              python3-numpy 1.24 and python3-can 4.1; cantools from PyPI)
#   /usr/local/bin/omr-fw      a symlink to the venv's omr-fw, so that it is on every PATH
#   /etc/omr-fw/robot.toml     the robot's configuration, written once from the defaults, with
#                              a host heartbeat timeout (the robot stops when the host goes away)
#   /var/lib/omr-fw            the service's state (0755: tables.omrt is readable by every user,
#                              so `omr-fw doctor --tables ...` runs from a login shell), and
#                              blackbox/ (0750, the service's user only)
#   /etc/systemd/system/omr-fw.service, /etc/systemd/network/80-can0.{network,link}
#
# For tests, OMR_ROOT=DIR installs under DIR instead of / (the paths written into files and
# symlinks stay the target's: /opt/omr-fw/...); apt-get, systemctl, useradd, id, install and
# python3 are taken from PATH, so a test puts recording fakes first.

# Refuse before anything else runs (the tests check this line's behaviour with a fake `id`).
if [ "$(id -u)" != "0" ]; then
    echo "install.sh: must run as root (it installs to /opt, /etc and systemd): sudo $0" >&2
    exit 1
fi

set -euo pipefail

SRC_DIR="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEPLOY_DIR="$SRC_DIR/deploy"
# The target's paths; R is the scratch root of a test ("" on the robot).
R="${OMR_ROOT:-}"
R="${R%/}"
PREFIX=/opt/omr-fw
VENV=$PREFIX/venv
BIN_LINK=/usr/local/bin/omr-fw
SVC_USER=omr-fw
CONF_DIR=/etc/omr-fw
CONFIG=$CONF_DIR/robot.toml
STATE_DIR=/var/lib/omr-fw
# World-readable so that the tables can be checked from a login shell (they hold no secret);
# omr-fw.service's StateDirectoryMode= must say the same, systemd applies it at every start.
STATE_MODE=0755
TABLES_MODE=0644
NETWORK_DIR=/etc/systemd/network
# SCHED_FIFO priority written into a new robot.toml: below the kernel's IRQ threads (50), and
# what LimitRTPRIO= in omr-fw.service allows.
RT_PRIORITY=40
# Host deadman written into a new robot.toml: while arming, running or stopping, no valid host
# frame for this long is a HostTimeout fault (zero setpoints, motors disabled). `omr-fw host
# hold` sends a heartbeat every 0.1 s, so 0.5 s is five lost frames in a row.
HOST_HEARTBEAT_TIMEOUT_S=0.5

log() { echo "install.sh: $*"; }

if [ ! -f "$SRC_DIR/pyproject.toml" ] || [ ! -f "$DEPLOY_DIR/omr-fw.service" ]; then
    echo "install.sh: $SRC_DIR is not an omr-fw checkout (no pyproject.toml, deploy/)" >&2
    exit 1
fi

log "system packages (numpy, python-can and pyserial from Debian, venv, iproute2, can-utils)"
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y --no-install-recommends \
    python3 python3-venv python3-pip python3-numpy python3-can python3-serial \
    iproute2 can-utils

log "user $SVC_USER"
if ! id -u "$SVC_USER" >/dev/null 2>&1; then
    # SocketCAN needs no group membership (raw CAN sockets are open to every user).
    useradd --system --user-group --home-dir "$STATE_DIR" --no-create-home \
        --shell /usr/sbin/nologin "$SVC_USER"
fi

log "directories"
install -d -m 0755 "$R$PREFIX" "$R$CONF_DIR" "$R/usr/local/bin"
install -d -m "$STATE_MODE" -o "$SVC_USER" -g "$SVC_USER" "$R$STATE_DIR"
install -d -m 0750 -o "$SVC_USER" -g "$SVC_USER" "$R$STATE_DIR/blackbox"

log "virtual environment $VENV"
if [ ! -x "$R$VENV/bin/python" ]; then
    python3 -m venv --system-site-packages "$R$VENV"
fi
# Build from a copy, so that root leaves no build files in the user's checkout.
BUILD_DIR="$(mktemp -d)"
trap 'rm -rf "$BUILD_DIR"' EXIT
tar -C "$SRC_DIR" --exclude=./.git --exclude=./.venv --exclude='*.egg-info' --exclude=./build \
    --exclude='./.*_cache' \
    -cf - . | tar -C "$BUILD_DIR" -xf -
# numpy and python-can satisfy the project's lower bounds from the system site-packages, so pip
# keeps them; cantools (not packaged by bookworm) and its pure-Python dependencies come from PyPI.
"$R$VENV/bin/python" -m pip install --upgrade --upgrade-strategy only-if-needed "$BUILD_DIR"
"$R$VENV/bin/omr-fw" --version
# On every PATH (sudo's secure_path too): the README's commands run as written.
ln -sfn "$VENV/bin/omr-fw" "$R$BIN_LINK"

if [ ! -f "$R$CONFIG" ]; then
    log "configuration $CONFIG (the paper's defaults on can0; edit it for this robot)"
    env -u OMR_FW_CONFIG "$R$VENV/bin/omr-fw" config show \
        --set bus.interface=socketcan --set bus.channel=can0 --set bus.bitrate=500000 \
        --set runtime.realtime_priority=$RT_PRIORITY --set runtime.mlockall=true \
        --set runtime.blackbox_dir="$STATE_DIR/blackbox" \
        --set monitor.host_heartbeat_timeout_s=$HOST_HEARTBEAT_TIMEOUT_S > "$R$CONFIG.new"
    chmod 0644 "$R$CONFIG.new"
    mv "$R$CONFIG.new" "$R$CONFIG"
else
    log "configuration $CONFIG exists, left alone"
fi

log "systemd unit and network files"
install -d -m 0755 "$R/etc/systemd/system" "$R$NETWORK_DIR"
install -m 0644 "$DEPLOY_DIR/omr-fw.service" "$R/etc/systemd/system/omr-fw.service"
install -m 0644 "$DEPLOY_DIR/80-can0.network" "$R$NETWORK_DIR/80-can0.network"
install -m 0644 "$DEPLOY_DIR/80-can0.link" "$R$NETWORK_DIR/80-can0.link"
systemctl daemon-reload
# systemd-networkd configures only can0 (the one link a .network file here matches);
# NetworkManager keeps eth0/wlan0. Its wait-online service would wait for links networkd does
# not manage, so it stays off (NetworkManager-wait-online serves network-online.target).
systemctl enable systemd-networkd.service
systemctl disable systemd-networkd-wait-online.service >/dev/null 2>&1 || true
systemctl restart systemd-networkd.service
systemctl enable omr-fw.service

overlay_found=no
for f in "$R/boot/firmware/config.txt" "$R/boot/config.txt"; do
    if [ -f "$f" ] && grep -Eq '^[[:space:]]*dtoverlay[[:space:]]*=[[:space:]]*mcp251' "$f"; then
        overlay_found=yes
    fi
done
if [ "$overlay_found" = no ]; then
    log "WARNING: no MCP2515 overlay in /boot/firmware/config.txt: add the lines of"
    log "  $DEPLOY_DIR/config.txt.snippet (oscillator= and interrupt= as on your HAT), then reboot"
fi

cat <<EOF
install.sh: done. Next:
  1. reboot if the overlay or the .link file is new (can0 appears, txqueuelen 1000)
  2. copy the tables baked on the workstation (omr-fw bake-tables --config robot.toml
     -o tables.omrt; scp tables.omrt <robot>:) into place:
     sudo install -o $SVC_USER -g $SVC_USER -m $TABLES_MODE tables.omrt $STATE_DIR/tables.omrt
  3. omr-fw doctor --bus can0 --config $CONFIG --tables $STATE_DIR/tables.omrt
     (rt-priority/memlock warnings there are the shell's limits; the service runs the same
     doctor under its own limits at each start, see journalctl -u omr-fw)
  4. sudo systemctl start omr-fw && journalctl -u omr-fw -f
  5. drive it from the host, which must keep sending (the deadman of $CONFIG):
     omr-fw host hold --bus can0   (Start, a heartbeat every 0.1 s; Ctrl-C sends Stop)
EOF
