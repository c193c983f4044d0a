services:
  teachbench:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8000:8000"   # API and web UI
      - "8080:8080"   # 3D view (viser)
    volumes:
      - teachbench-data:/data
    environment:
      TEACHBENCH_WORKERS: "1"
      # TEACHBENCH_TOKEN: "set-a-secret"   # writes then need Authorization: Bearer <token>
volumes:
  teachbench-data:
