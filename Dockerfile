# Slim image of JPAL-HA Lab. Until the web app exists it runs the simulation CLI:
#   docker build -t jpal-ha-lab . && docker run --rm jpal-ha-lab simulate --algorithm jpal-ha --trials 10
# PyPI's torch wheel for Linux is the large CUDA build; to get the CPU-only build, pass the index
# that serves it: docker build --build-arg PIP_EXTRA_INDEX_URL=<cpu wheel index> .
FROM python:3.11-slim
ARG PIP_EXTRA_INDEX_URL=""
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} PIP_NO_CACHE_DIR=1
WORKDIR /srv/jpal
COPY pyproject.toml README.md ./
COPY app ./app
RUN pip install . && useradd --create-home jpal
USER jpal
ENTRYPOINT ["jpal"]
CMD ["--help"]
