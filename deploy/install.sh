#!/usr/bin/env bash
# Installs the stack on the robot's control PC and checks the machine for real-time operation.
#
#   deploy/install.sh [--root DIR] [--prefix /opt/hrp4] [--user hrp4] [--group realtime]
#                     [--iob-library /opt/hrp4/vendor/libiob.so]
#
# Installs, under DIR (default /):
#   PREFIX/bin/{stack,hal-hrp4,rt-loop,pattern-worker,hrp4-irq-affinity}   (from target/release)
#   PREFIX/share/hrp4/models/hrp4c/                  the robot model and configuration
#   /etc/hrp4/scenario.toml                          the run on the robot (kept if present)
#   /etc/systemd/system/hrp4-stack.service, hrp4-irq-affinity.service
#   /etc/security/limits.d/99-hrp4.conf             rtprio 95, memlock unlimited for GROUP
#   /etc/systemd/logind.conf.d/hrp4.conf             RemoveIPC=no
#   /var/log/hrp4/                                   MCAP logs and the summary
# With DIR = / it also creates USER and GROUP and reloads systemd; it never enables or starts the
# stack (`systemctl start hrp4-stack` is the operator's). Then it checks the kernel (PREEMPT_RT,
# isolcpus/nohz_full/rcu_nocbs for the rt-loop's core) and prints what is missing and how to fix
# it; missing real-time set-up is a warning, not an error (the stack runs, with worse latency).
set -euo pipefail
cd "$(dirname "$0")/.."
root=/
prefix=/opt/hrp4
user=hrp4
group=realtime
iob_library=/opt/hrp4/vendor/libiob.so
while [ $# -gt 0 ]; do
  case "$1" in
    --root) root="$2"; shift 2 ;;
    --prefix) prefix="$2"; shift 2 ;;
    --user) user="$2"; shift 2 ;;
    --group) group="$2"; shift 2 ;;
    --iob-library) iob_library="$2"; shift 2 ;;
    -h|--help) sed -n '2,20p' "$0"; exit 0 ;;
    *) echo "error: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
for bin in stack hal-hrp4 rt-loop pattern-worker; do
  [ -x "target/release/$bin" ] || { echo "error: target/release/$bin missing: run cargo xtask build first" >&2; exit 2; }
done
rt_core=$(awk '/^\[rt\]/{in_rt=1; next} /^\[/{in_rt=0} in_rt && $1=="core" {print $3}' robot-model/models/hrp4c/robot.toml)
[ -n "$rt_core" ] || { echo "error: no [rt] core in robot-model/models/hrp4c/robot.toml" >&2; exit 2; }

r="${root%/}"
subst() { sed -e "s|@PREFIX@|$prefix|g" -e "s|@USER@|$user|g" -e "s|@GROUP@|$group|g" \
              -e "s|@RT_CORE@|$rt_core|g" -e "s|@IOB_LIBRARY@|$iob_library|g" "$1"; }
install -d "$r$prefix/bin" "$r$prefix/share/hrp4/models" "$r/etc/hrp4" "$r/etc/systemd/system" \
  "$r/etc/security/limits.d" "$r/etc/systemd/logind.conf.d" "$r/var/log/hrp4"
for bin in stack hal-hrp4 rt-loop pattern-worker; do
  install -m 0755 "target/release/$bin" "$r$prefix/bin/$bin"
done
install -m 0755 deploy/hrp4-irq-affinity.sh "$r$prefix/bin/hrp4-irq-affinity"
rm -rf "$r$prefix/share/hrp4/models/hrp4c"
cp -r robot-model/models/hrp4c "$r$prefix/share/hrp4/models/hrp4c"
if [ -e "$r/etc/hrp4/scenario.toml" ]; then
  echo "kept the existing /etc/hrp4/scenario.toml"
else
  subst deploy/scenario.toml > "$r/etc/hrp4/scenario.toml"
fi
subst deploy/systemd/hrp4-stack.service > "$r/etc/systemd/system/hrp4-stack.service"
subst deploy/systemd/hrp4-irq-affinity.service > "$r/etc/systemd/system/hrp4-irq-affinity.service"
subst deploy/limits-hrp4.conf > "$r/etc/security/limits.d/99-hrp4.conf"
cp deploy/logind-hrp4.conf "$r/etc/systemd/logind.conf.d/hrp4.conf"

if [ "$r" = "" ]; then
  getent group "$group" > /dev/null || groupadd --system "$group"
  id -u "$user" > /dev/null 2>&1 || useradd --system --gid "$group" --home-dir /var/log/hrp4 "$user"
  chown "$user:$group" /var/log/hrp4
  systemctl daemon-reload 2>/dev/null || echo "warning: systemctl daemon-reload failed (no systemd?)"
  echo "installed; start with: systemctl start hrp4-stack   (logs in /var/log/hrp4)"
else
  echo "staged under $root (no user, group or systemd changes)"
fi

# Checks of this machine (warnings only).
warn=0
check() { if eval "$2"; then echo "ok:   $1"; else echo "WARN: $1 -- $3"; warn=$((warn + 1)); fi; }
cmdline=$(cat /proc/cmdline 2>/dev/null || true)
check "PREEMPT_RT kernel" 'uname -v | grep -q PREEMPT_RT' "install a PREEMPT_RT kernel (Debian: linux-image-rt-amd64)"
# Whether the kernel argument $1 (a CPU list such as "1", "1-3" or "managed_irq,domain,1") lists
# core $2.
covers() {
  local value item
  value=$(tr ' ' '\n' <<< "$cmdline" | sed -n "s/^$1=//p" | tail -1)
  IFS=',' read -ra items <<< "$value"
  for item in "${items[@]}"; do
    if [[ "$item" =~ ^([0-9]+)-([0-9]+)$ ]]; then
      (( BASH_REMATCH[1] <= $2 && $2 <= BASH_REMATCH[2] )) && return 0
    elif [[ "$item" =~ ^[0-9]+$ ]]; then
      (( item == $2 )) && return 0
    fi
  done
  return 1
}
for arg in isolcpus nohz_full rcu_nocbs; do
  check "$arg covers core $rt_core" "covers $arg $rt_core" \
    "add '$arg=$rt_core' to GRUB_CMDLINE_LINUX in /etc/default/grub, update-grub, reboot"
done
check "iob library $iob_library present" "[ -f \"$iob_library\" ]" "install the vendor's library there or pass --iob-library"
echo "$warn warning(s)"
