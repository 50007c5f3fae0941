#!/bin/sh
# Moves every movable device interrupt (and the default for new ones) off core $1, the rt-loop's
# core (`rt.core` of the robot configuration). Interrupts that cannot move are listed.
set -u
rt_core="${1:?usage: hrp4-irq-affinity RT_CORE}"
cores=$(nproc --all)
mask=0
i=0
while [ "$i" -lt "$cores" ]; do
  [ "$i" -ne "$rt_core" ] && mask=$((mask | (1 << i)))
  i=$((i + 1))
done
hex=$(printf '%x' "$mask")
echo "$hex" > /proc/irq/default_smp_affinity 2>/dev/null || echo "default_smp_affinity: not writable"
for irq in /proc/irq/[0-9]*; do
  echo "$hex" > "$irq/smp_affinity" 2>/dev/null || echo "irq $(basename "$irq"): stays where it is"
done
echo "device interrupts moved to cores mask 0x$hex (core $rt_core kept free)"
