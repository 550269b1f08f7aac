# One image for every wallfollow service; compose.yaml picks the service with `service NAME`.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app

COPY . .
# pyproject.toml names README.md as the long description; tolerate a build context without it.
RUN [ -f README.md ] || touch README.md; pip install .

# Numba caches its JIT output next to the code; give it a writable place.
ENV NUMBA_CACHE_DIR=/tmp/numba
# Services run as clients of the router named in WF_CONNECT (see compose.yaml).
ENV WF_ZENOH_MODE=client WF_CONNECT=tcp/router:7447 WF_CAR=car0

ENTRYPOINT ["wallfollow"]
CMD ["--help"]
