# The enact image: one image, three services (see docker-compose.yml).
# torch is pinned to 2.13.0; pass a CPU wheel index with
#   docker build --build-arg PIP_EXTRA_INDEX_URL=<index> .
# to avoid pulling the much larger CUDA build.
FROM python:3.11-slim
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY agent ./agent
COPY sim ./sim
COPY services ./services
COPY clients ./clients
COPY experiments ./experiments
RUN pip install torch==2.13.0 && pip install . \
    && cd / && python -c "from services.tasks.docking import warm_up; warm_up()"  # numba compiles into its cache once
RUN useradd --create-home enact && mkdir -p /data/checkpoints && chown enact /data/checkpoints
USER enact
ENV ENACT_CHECKPOINT_DIR=/data/checkpoints
EXPOSE 8000
CMD ["enact", "--help"]
