# docker compose -f docker/compose.yaml up --build            (SQLite in the data volume)
# docker compose -f docker/compose.yaml --profile postgres up --build   (and set the URL below)
services:
  teachbench:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "127.0.0.1:8000:8000"   # API and web UI
      - "127.0.0.1:8080:8080"   # 3D view (viser)
    volumes:
      - teachbench-data:/data
    environment:
      TEACHBENCH_WORKERS: "1"
      # TEACHBENCH_TOKEN: "set-a-secret"    # writes then need Authorization: Bearer <token>
      # TEACHBENCH_DATABASE_URL: "postgresql+psycopg://teachbench:teachbench@postgres:5432/teachbench"
  postgres:
    profiles: ["postgres"]
    image: postgres:16
    environment:
      POSTGRES_USER: teachbench
      POSTGRES_PASSWORD: teachbench
      POSTGRES_DB: teachbench
    volumes:
      - teachbench-pg:/var/lib/postgresql/data
volumes:
  teachbench-data:
  teachbench-pg:
