# Production layout: PostgreSQL + Redis, a one-shot migration, the API and N workers, configured by environment.
#   docker compose up -d --scale worker=4
#   docker compose run --rm api diffopt keys create --name lab-a
# Workers on other machines join by pointing at the same DATABASE_URL, BROKER_URL and upload volume (or S3).
# The image has Blender (Dockerfile), so the workers write the fbx export and the API, seeing `blender` on its
# PATH, accepts it; with an API image built without Blender, set DIFFOPT_EXPORT_TOOLS='["blender"]' on the API.

x-service-env: &service-env
  DIFFOPT_ENVIRONMENT: production
  DATABASE_URL: postgresql+psycopg2://diffopt:${POSTGRES_PASSWORD:-diffopt}@postgres:5432/diffopt
  BROKER_URL: redis://redis:6379/0
  UPLOAD_DIR: /data/uploads
  DIFFOPT_DATA_DIR: /data
  DIFFOPT_MAX_UPLOAD_BYTES: "524288000"
  DIFFOPT_MAX_ACTIVE_JOBS_PER_KEY: "4"
  DIFFOPT_MAX_ATTEMPTS: "3"
  DIFFOPT_UPLOAD_RETENTION_S: "0"

x-app: &app
  build: .
  image: diffopt:latest
  environment: *service-env
  volumes:
    - uploads:/data
  restart: unless-stopped

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: diffopt
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-diffopt}
      POSTGRES_DB: diffopt
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U diffopt -d diffopt"]
      interval: 5s
      retries: 20
    restart: unless-stopped

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 20
    restart: unless-stopped

  migrate:
    <<: *app
    command: ["alembic", "upgrade", "head"]
    restart: "no"
    depends_on:
      postgres:
        condition: service_healthy

  api:
    <<: *app
    command: ["uvicorn", "app.main:create_app", "--factory", "--host", "0.0.0.0", "--port", "8000",
              "--workers", "2", "--proxy-headers", "--no-access-log"]  # /metrics counts requests
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      retries: 6
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy

  worker:
    <<: *app
    command: ["celery", "-A", "worker.celery_app", "worker", "--pool", "prefork", "--concurrency", "1",
              "--queues", "diffopt", "--loglevel", "INFO", "--without-gossip", "--without-mingle"]
    environment:
      <<: *service-env
      DIFFOPT_TORCH_THREADS: "2"
    stop_grace_period: 2m
    deploy:
      replicas: 2
      resources:
        limits:
          cpus: "2"
          memory: 8g
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy

volumes:
  pgdata:
  redisdata:
  uploads:
