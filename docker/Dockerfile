# teachbench: the API, web UI, job worker and 3D view in one container.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 1000 teachbench
WORKDIR /app
COPY pyproject.toml README.md ./
COPY server server
COPY storage storage
COPY webui webui
# The CPU build of torch: the default index would pull a multi-GB CUDA build.
# EXTRAS=postgres,cluster adds Ray, for workers that send study configurations to a Ray cluster.
ARG EXTRAS=postgres
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu \
    && pip install --no-cache-dir ".[${EXTRAS}]"
RUN mkdir /data && chown teachbench /data
USER teachbench
# numba compiles the FK, IK, camera ray and GRU now, into the user's cache (from /: the installed package, as at run time).
RUN cd / && python -c "from server.app import load_compiled_code; load_compiled_code()"
# Inside the container every address is the container's own; compose publishes the ports on loopback only.
ENV TEACHBENCH_HOST=0.0.0.0 TEACHBENCH_VISER_HOST=0.0.0.0 TEACHBENCH_DATA_DIR=/data
VOLUME /data
EXPOSE 8000 8080
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s CMD curl -fsS http://127.0.0.1:8000/api/health || exit 1
CMD ["teachbench", "serve", "--example"]
