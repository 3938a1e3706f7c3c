#!/usr/bin/env bash
# Install the Debian packages drake-imp uses outside Python, when missing:
#   graphviz (the `dot` program: diagram.svg, `drake-imp graph`) and
#   chromium (headless screenshot test of the Meshcat replay).
# Needs root and apt-get; otherwise prints what is missing and carries on.
set -u
need=()
command -v dot >/dev/null 2>&1 || need+=(graphviz)
command -v chromium >/dev/null 2>&1 || need+=(chromium)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing Debian packages: ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  for attempt in 1 2 3; do
    if (apt-get update -qq && apt-get install -y -qq "${need[@]}") \
        >/tmp/drake_imp_sysdeps.log 2>&1; then
      exit 0
    fi
    echo "apt-get attempt $attempt failed; retrying" && sleep 5
  done
  echo "warning: apt-get install ${need[*]} failed (see /tmp/drake_imp_sysdeps.log)"
else
  echo "note: missing ${need[*]} (install with: sudo apt-get install ${need[*]})"
fi
exit 0
