#!/bin/sh
# Makes the deployment's credentials: one random password per service user
# (fleet, region-0 … region-N-1, deepc, lp, dashboard) in DIR/<user>.password, and the
# router's dictionary DIR/dictionary.txt (user:password lines). Nothing here
# is ever committed (deploy/secrets/ is ignored by git).
#
#   deploy/credentials.sh [DIR] [REGIONS]     (defaults: deploy/secrets, 5)
#
# An existing DIR is refused (credentials are never overwritten silently):
# remove it to make new ones.
set -eu
dir=${1:-$(dirname "$0")/secrets}
regions=${2:-5}
if [ -e "$dir" ]; then
  echo "error: $dir exists; remove it to make new credentials" >&2
  exit 1
fi
umask 077
mkdir -p "$dir"
users="fleet deepc lp dashboard"
r=0
while [ "$r" -lt "$regions" ]; do
  users="$users region-$r"
  r=$((r + 1))
done
for user in $users; do
  password=$(head -c 24 /dev/urandom | od -An -tx1 | tr -d ' \n')
  printf '%s\n' "$password" > "$dir/$user.password"
  printf '%s:%s\n' "$user" "$password" >> "$dir/dictionary.txt"
done
# Readable by their owner only (the containers run as root and mount the
# directory read-only).
echo "credentials for: $users" >&2
echo "in $dir" >&2
