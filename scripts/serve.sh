#!/usr/bin/env bash
# One machine: the API on a port and a Celery worker with one process per core. Ctrl-C stops both.
set -euo pipefail
port=${1:-8000}
workers=${2:-$(nproc)}
: "${IVC_API_TOKENS:=demo:demo-token-change-me}"
export IVC_API_TOKENS
mkdir -p "${IVC_DATA_DIR:-var}"
.venv/bin/celery -A services.worker.tasks worker --loglevel=INFO --concurrency "$workers" &
worker=$!
trap 'kill $worker 2>/dev/null; wait $worker 2>/dev/null' EXIT INT TERM
echo "API on http://127.0.0.1:$port (docs at /docs); tokens from IVC_API_TOKENS"
.venv/bin/uvicorn services.api.main:app --host 127.0.0.1 --port "$port"
