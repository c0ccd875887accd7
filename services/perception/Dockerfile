# LGR perception service. Build from the repository root:
#   docker build -f services/perception/Dockerfile -t lgr-perception .
# torch (CPU) for the `learned` detector; its weights ship inside the package.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
# The CPU build of torch: the default PyPI wheel is the multi-GB CUDA build.
RUN pip install --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0"
WORKDIR /app
COPY libs/lgr-common libs/lgr-common
COPY libs/lgr-cli libs/lgr-cli
COPY services/perception services/perception
RUN pip install ./libs/lgr-common ./libs/lgr-cli ./services/perception

RUN useradd --create-home --uid 10001 lgr
USER lgr

HEALTHCHECK --interval=10s --timeout=10s --start-period=30s --retries=3 \
    CMD ["lgr", "status", "--service", "perception", "--here", "--wait", "5"]
CMD ["lgr", "perception"]
