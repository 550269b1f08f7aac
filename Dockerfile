# One image for every wallfollow service; compose.yaml picks the service with `service NAME`.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /app

COPY . .
# pyproject.toml names README.md as the long description; tolerate a build context without it.
# The deploy extra: `wallfollow security init` (compose's security-init) makes the certificates.
RUN [ -f README.md ] || touch README.md; pip install '.[deploy]'

# Numba caches its JIT output next to the code; give it a writable place.
ENV NUMBA_CACHE_DIR=/tmp/numba
# Services run as TLS clients of the router named in WF_CONNECT, each logged in as itself (see compose.yaml).
ENV WF_ZENOH_MODE=client WF_CONNECT=tls/router:7447 WF_CAR=car0

ENTRYPOINT ["wallfollow"]
CMD ["--help"]
