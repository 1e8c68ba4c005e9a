# visplan scaled out (docs/service.md, "Scaling out"): two API servers and two Celery
# workers on one PostgreSQL store and one Redis broker. No disk is shared: parts, results
# and GLBs live in PostgreSQL (VISPLAN_ARTIFACT_STORE=database, the Celery default); each
# container's /data is only its own cache.
#
#   docker compose up -d --build        # then http://localhost:8001/docs and :8002/docs
#   docker compose up -d --scale worker=4   (more workers: copy a worker service, or scale)
#
# Validated against the Compose Specification's JSON schema by tests/test_deployment.py;
# no Docker engine runs where visplan is tested, so this file was never started there.

x-visplan-env: &visplan-env
  VISPLAN_EXECUTOR: celery
  VISPLAN_BROKER_URL: redis://redis:6379/0
  VISPLAN_DATABASE_URL: postgresql://visplan:visplan@postgres:5432/visplan
  VISPLAN_JOB_TIMEOUT: "900"
  VISPLAN_MAX_ATTEMPTS: "3"
  VISPLAN_LOG_LEVEL: INFO

x-api: &api
  build: .
  image: visplan:local
  command: ["serve", "--executor", "celery", "--host", "0.0.0.0", "--port", "8000"]
  environment:
    <<: *visplan-env
  depends_on:
    postgres: {condition: service_healthy}
    redis: {condition: service_healthy}
  healthcheck:
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=4)"]
    interval: 15s
    timeout: 5s
    start_period: 30s
    retries: 3
  restart: unless-stopped

x-worker: &worker
  image: visplan:local
  command: ["worker", "--concurrency", "2", "--hostname", "visplan@%h"]
  environment:
    <<: *visplan-env
  depends_on:
    postgres: {condition: service_healthy}
    redis: {condition: service_healthy}
    api1: {condition: service_started}  # it builds the image and migrates the store
  healthcheck:
    test: ["CMD-SHELL", "celery --broker \"$$VISPLAN_BROKER_URL\" inspect ping --timeout 5 --destination \"visplan@$$(hostname)\""]
    interval: 30s
    timeout: 15s
    start_period: 30s
    retries: 3
  # a warm shutdown lets running jobs finish; what is still running after this is
  # re-delivered to another worker
  stop_grace_period: 60s
  restart: unless-stopped

services:
  api1:
    <<: *api
    ports: ["8001:8000"]
  api2:
    <<: *api
    ports: ["8002:8000"]
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_healthy}
      api1: {condition: service_started}
  worker1: *worker
  worker2: *worker
  postgres:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: visplan
      POSTGRES_PASSWORD: visplan
      POSTGRES_DB: visplan
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "visplan", "-d", "visplan"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped
  redis:
    image: redis:7-bookworm
    # the job store re-sends the messages of queued jobs a restarted broker lost; append-only
    # persistence keeps them anyway
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

volumes:
  pgdata: {}
  redisdata: {}
