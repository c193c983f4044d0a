# teachbench in a container: the API, web UI, job worker and 3D view on their default ports.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY server server
COPY storage storage
COPY webui webui
# The CPU build of torch: the default index would pull a multi-GB CUDA build.
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu \
    && pip install --no-cache-dir .
ENV TEACHBENCH_HOST=0.0.0.0 TEACHBENCH_DATA_DIR=/data
VOLUME /data
EXPOSE 8000 8080
CMD ["teachbench", "serve", "--example"]
