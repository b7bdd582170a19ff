# The service on one host: API, worker, Redis broker, PostgreSQL, and a shared artifact volume.
# No Docker engine runs on the development machines; `make serve` is the equivalent there.
# Set IVC_API_TOKENS (tenant:token pairs) in the environment or an .env file before `docker compose up`.
x-ivc-env: &ivc-env
  IVC_DATA_DIR: /data
  IVC_DATABASE_URL: postgresql+psycopg://ivc:ivc@postgres:5432/ivc
  IVC_BROKER_URL: redis://redis:6379/0
  IVC_API_TOKENS: ${IVC_API_TOKENS:?set IVC_API_TOKENS to tenant:token pairs}
  IVC_MAX_UPLOAD_BYTES: ${IVC_MAX_UPLOAD_BYTES:-4294967296}
  IVC_STAGE_TIME_LIMITS_S: '{"segment": 1800, "centerline": 1800, "surface": 1800, "place": 1800}'
  IVC_QUEUE: ivc

services:
  api:
    build: .
    command: ["uvicorn", "services.api.main:app", "--host", "0.0.0.0", "--port", "8000"]
    environment: *ivc-env
    ports: ["8000:8000"]
    volumes: ["artifacts:/data"]
    depends_on:
      redis: {condition: service_healthy}
      postgres: {condition: service_healthy}
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      retries: 5

  worker:
    build: .
    command: ["celery", "-A", "services.worker.tasks", "worker", "--loglevel", "INFO"]
    environment: *ivc-env
    volumes: ["artifacts:/data"]
    depends_on:
      redis: {condition: service_healthy}
      postgres: {condition: service_healthy}

  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 10

  postgres:
    image: postgres:15-alpine
    environment:
      POSTGRES_USER: ivc
      POSTGRES_PASSWORD: ivc
      POSTGRES_DB: ivc
    volumes: ["postgres:/var/lib/postgresql/data"]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "ivc"]
      interval: 5s
      retries: 10

volumes:
  artifacts:
  postgres:
