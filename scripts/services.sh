#!/usr/bin/env bash
# Start Redis (loopback) and PostgreSQL where they are not answering. Tests make their own scratch
# databases on the PostgreSQL server (as user postgres, trust auth on loopback).
set -euo pipefail
if ! redis-cli -h 127.0.0.1 -p 6379 ping >/dev/null 2>&1; then
  echo "starting redis on 127.0.0.1:6379"
  mkdir -p /var/lib/redis /var/log/redis
  redis-server --daemonize yes --bind 127.0.0.1 --port 6379 --save "" --appendonly no \
    --dir /var/lib/redis --logfile /var/log/redis/ivc.log
  for _ in $(seq 50); do redis-cli -h 127.0.0.1 ping >/dev/null 2>&1 && break; sleep 0.1; done
fi
if ! pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null; then
  version=$(ls /etc/postgresql 2>/dev/null | sort -V | tail -n 1)
  if [ -z "$version" ]; then
    echo "no PostgreSQL cluster found; the tests that need it will be skipped" >&2
  else
    echo "starting PostgreSQL $version"
    pg_ctlcluster --skip-systemctl-redirect "$version" main start || true
    for _ in $(seq 100); do pg_isready -q -h 127.0.0.1 -p 5432 && break; sleep 0.2; done
  fi
fi
if pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null && id postgres >/dev/null 2>&1; then
  # The tests log in as ivc_test (password ivc_test, may create databases): this works with
  # Debian's default password authentication on loopback as well as with trust.
  as_postgres() { (cd / && su postgres -c "psql -qtAc \"$1\""); }
  if ! as_postgres "SELECT 1 FROM pg_roles WHERE rolname = 'ivc_test'" | grep -q 1; then
    as_postgres "CREATE ROLE ivc_test LOGIN CREATEDB PASSWORD 'ivc_test'"
  fi
fi
