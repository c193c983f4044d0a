# A lab: one server, job workers, PostgreSQL. Artefacts (checkpoints, reports, datasets) live in the
# database, so workers need no shared disk and may run on other machines (see README, "Running for a lab").
#   docker compose -f docker/compose.lab.yaml up --build --scale worker=2
# A worker elsewhere (the GPU box): the same image with
#   teachbench worker --database-url postgresql+psycopg://teachbench:PASSWORD@SERVER-HOST:5432/teachbench
x-teachbench: &teachbench
  build:
    context: ..
    dockerfile: docker/Dockerfile
    args:
      EXTRAS: postgres,cluster
  environment: &environment
    TEACHBENCH_DATABASE_URL: postgresql+psycopg://teachbench:${POSTGRES_PASSWORD:-teachbench}@postgres:5432/teachbench
    # TEACHBENCH_RAY_ADDRESS: "ray-head:6379"   # study jobs' configurations as tasks on a Ray cluster
  depends_on:
    postgres:
      condition: service_healthy

services:
  server:
    <<: *teachbench
    command: ["teachbench", "serve", "--example"]
    ports:
      - "127.0.0.1:8000:8000"   # API and web UI
      - "127.0.0.1:8080:8080"   # 3D view (viser)
    environment:
      <<: *environment
      TEACHBENCH_WORKERS: "0"   # jobs go to the worker service
      # TEACHBENCH_TOKEN: "set-a-secret"    # writes then need Authorization: Bearer <token>
    volumes:
      - server-cache:/data
  worker:
    <<: *teachbench
    command: ["teachbench", "worker", "--processes", "1"]
    volumes:
      - worker-cache:/data      # this worker's artefact cache and scratch: nothing shared
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: teachbench
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-teachbench}
      POSTGRES_DB: teachbench
    ports:
      - "127.0.0.1:5432:5432"   # publish on the lab network instead for workers on other machines
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U teachbench -d teachbench"]
      interval: 5s
      retries: 20
    volumes:
      - postgres-data:/var/lib/postgresql/data

volumes:
  server-cache:
  worker-cache:
  postgres-data:
