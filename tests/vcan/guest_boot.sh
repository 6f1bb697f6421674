# Stage 2 of the vcan guest's boot, run by busybox sh as PID 1 from the initramfs of
# tests/vcan/guest.py once the host's root is mounted read-only at /newroot (9p).
#
# Kernel command line (passed to PID 1 as environment variables):
#   softarm_job    host path of the job folder (9p tag softarm_job, read-write): job.sh to run;
#                  this script writes boot_s, stdout, stderr, rc (or setup_error) there
#   softarm_out    host path of the output folder (9p tag softarm_out, read-write), or empty
#   softarm_kdir   host path of the unpacked kernel package (for modprobe -d)
#   softarm_home   host HOME, made writable like /tmp and /var/tmp: an overlay of the host's
#                  folder whose changes stay in the guest's RAM
#   softarm_vcan   comma-separated vcan interfaces to create and bring up
# Both shared folders are mounted at their host paths, so paths mean the same on both sides.

R=/newroot
J="$R$softarm_job"
NINEP=trans=virtio,version=9p2000.L,msize=512000
export PATH=/bin:/usr/sbin:/usr/bin:/sbin

log() { echo "softarm-guest: $*"; }

halt() {
    sync
    poweroff -f
    echo o > /proc/sysrq-trigger
}

fail() {
    log "$*"
    [ -d "$J" ] && echo "$*" > "$J/setup_error"
    halt
}

mount -t proc proc "$R/proc" || fail "cannot mount /proc"
mount -t sysfs sysfs "$R/sys" || fail "cannot mount /sys"
mount -t devtmpfs devtmpfs "$R/dev" || fail "cannot mount /dev"
mkdir -p "$R/dev/pts" "$R/dev/shm"
mount -t devpts devpts "$R/dev/pts"
mount -t tmpfs -o mode=1777 tmpfs "$R/dev/shm"
[ -d "$R/run" ] && mount -t tmpfs -o mode=0755 tmpfs "$R/run"

# Host folder $1 becomes writable in the guest: an overlay whose changes stay in RAM.
mkdir -p /overlay && mount -t tmpfs tmpfs /overlay
n=0
writable() {
    [ -d "$R$1" ] || return 0
    n=$((n + 1))
    mkdir -p "/overlay/$n/up" "/overlay/$n/work"
    opts="lowerdir=$R$1,upperdir=/overlay/$n/up,workdir=/overlay/$n/work"
    mount -t overlay -o "xino=off,$opts" overlay "$R$1" \
        || mount -t overlay -o "$opts" overlay "$R$1" \
        || log "$1 stays read-only"
}
writable /tmp
writable /var/tmp
[ -n "$softarm_home" ] && writable "$softarm_home"

mkdir -p "$J" && mount -t 9p -o "$NINEP" softarm_job "$J" || fail "cannot mount the job folder"
if [ -n "$softarm_out" ]; then
    mkdir -p "$R$softarm_out" && mount -t 9p -o "$NINEP" softarm_out "$R$softarm_out" \
        || fail "cannot mount the output folder $softarm_out"
fi

chroot "$R" /usr/sbin/ip link set up dev lo
chroot "$R" /usr/sbin/modprobe -d "$softarm_kdir" -a can_raw can_bcm vcan > "$J/setup.log" 2>&1 \
    || fail "modprobe vcan failed: $(cat "$J/setup.log")"
for i in $(echo "$softarm_vcan" | tr , ' '); do
    chroot "$R" /usr/sbin/ip link add dev "$i" type vcan >> "$J/setup.log" 2>&1 \
        && chroot "$R" /usr/sbin/ip link set up dev "$i" >> "$J/setup.log" 2>&1 \
        || fail "cannot bring up $i: $(cat "$J/setup.log")"
done

cut -d' ' -f1 /proc/uptime > "$J/boot_s"
chroot "$R" /bin/sh "$softarm_job/job.sh" < /dev/null > "$J/stdout" 2> "$J/stderr"
echo $? > "$J/rc"
halt
