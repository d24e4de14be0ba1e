#!/bin/sh
# Runs inside the virtme-ng VM that tests/system/test_socketcan_vm.py boots: brings up vcan0, runs
# the given command in the checkout with a VM-local scratch folder, then copies that folder to the
# host-shared one. Any failure here fails the VM leg (set -e, and the harness requires every
# SocketCAN test to have passed, so a broken vcan0 can never turn into skipped tests).
#
# usage: run-in-vm.sh CHECKOUT SCRATCH SHARED PYTHON [ARG ...]
#   SCRATCH  a folder on the VM's own tmpfs (fast; gone with the VM), created here
#   SHARED   a folder shared read-write with the host (vng --rwdir): SCRATCH is copied into it
#   PYTHON [ARG ...]  the command (the checkout's interpreter and its arguments); PYTHON also
#            times tests/vm/speed.py before and after it, for the VM's speed against the host
set -eu
checkout=$1 scratch=$2 shared=$3
shift 3
modprobe vcan
ip link add dev vcan0 type vcan
ip link set up vcan0
# Every socket's receive queue holds 8 MiB (some 10 s of the emulator's 600 frames/s, at about
# 800 bytes of kernel memory a frame) instead of 208 KiB (a third of a second): a process of
# the emulated CPU that stalls, or a burst of frames after the emulator's late steps, must not
# make the kernel drop frames (see STALL_REASONS in tests/support/realbus.py), as it would not on a
# target that keeps its deadlines.
echo 8388608 > /proc/sys/net/core/rmem_max
echo 8388608 > /proc/sys/net/core/rmem_default
echo "omr-vm: vcan0 up, kernel $(uname -r), $(nproc) CPUs," \
     "receive queues $(cat /proc/sys/net/core/rmem_default) bytes"
mkdir -p "$scratch"
cd "$checkout"
# The host's root is shared read-only: no bytecode caches can be written (nor are they needed).
export PYTHONDONTWRITEBYTECODE=1
# Tells the tests they run on an emulated CPU: their hang bounds (never assertions) grow.
export OMR_VM=1
# Hypothesis keeps its example database under the checkout by default (read-only here).
export HYPOTHESIS_STORAGE_DIRECTORY="$scratch/hypothesis"
"$1" tests/vm/speed.py || echo "omr-vm: the speed probe failed" >&2
rc=0
"$@" || rc=$?
"$1" tests/vm/speed.py || echo "omr-vm: the speed probe failed" >&2
cp -r "$scratch/." "$shared/" || echo "omr-vm: could not copy $scratch to $shared" >&2
exit "$rc"
