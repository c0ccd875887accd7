# LGR navigator service. Build from the repository root:
#   docker build -f services/navigator/Dockerfile -t lgr-navigator .
# No torch in this image. Also runs `lgr eval --mode services` (the evaluator: apps/lgr-eval, which
# needs no other service package in that mode; tests/eval/test_evaluator_image.py).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 \
    HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1
WORKDIR /app
COPY libs/lgr-common libs/lgr-common
COPY libs/lgr-cli libs/lgr-cli
COPY services/navigator services/navigator
COPY apps/lgr-eval apps/lgr-eval
RUN pip install ./libs/lgr-common ./libs/lgr-cli ./services/navigator ./apps/lgr-eval

RUN useradd --create-home --uid 10001 lgr
USER lgr

HEALTHCHECK --interval=10s --timeout=10s --start-period=30s --retries=3 \
    CMD ["lgr", "status", "--service", "navigator", "--here", "--wait", "5"]
CMD ["lgr", "navigator"]
