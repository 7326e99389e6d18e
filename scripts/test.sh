#!/usr/bin/env bash
# The test command (README): install everything from the repository's own files, start the services the
# integration tests need (Redis, PostgreSQL) if they are not running, then run the whole suite.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/pip install -q --disable-pip-version-check -e '.[dev,video]'

# System tools for the export and viewer tests (Debian packages; present on most dev machines already).
need=()
command -v chromium >/dev/null || need+=(chromium)
command -v node >/dev/null || need+=(nodejs npm)
# Blender (Debian 12: 3.4.1) for the Blender import tests and the FBX export; its glTF importer needs the system
# numpy. 168 packages, about 2 minutes on a clean machine (docs/exports.md); without root the tests skip.
command -v blender >/dev/null || need+=(blender)
dpkg -s python3-numpy >/dev/null 2>&1 || need+=(python3-numpy)
if [ ${#need[@]} -gt 0 ] && [ "$(id -u)" = 0 ]; then
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
fi
if [ -f package-lock.json ]; then
    npm ci --no-audit --no-fund --loglevel=error
fi

if ! redis-cli -h 127.0.0.1 -p 6379 ping >/dev/null 2>&1; then
    redis-server --daemonize yes --bind 127.0.0.1 --port 6379 --save "" --appendonly no \
        --dir /tmp --logfile /tmp/diffopt-redis.log
fi
if ! pg_isready -h 127.0.0.1 -p 5432 >/dev/null 2>&1; then
    pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql)" main start
    for _ in $(seq 30); do pg_isready -h 127.0.0.1 -p 5432 >/dev/null 2>&1 && break; sleep 1; done
fi

exec .venv/bin/python -m pytest -q -p no:cacheprovider --durations=15 "$@"
