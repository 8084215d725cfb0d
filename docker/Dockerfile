# syntax=docker/dockerfile:1
# The radiosity server and client, built from this repository on Debian 12 with Debian
# packages only. Build from the repository root:
#   docker build -f docker/Dockerfile -t radiosity .
#   docker run --rm -p 50051:50051 radiosity
# The image runs radiosity-server as an unprivileged user, listening on 0.0.0.0:50051; its
# health check asks gRPC's standard health service through `radiosity health`.

FROM debian:12 AS build
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      g++ cmake make pkg-config \
      libtbb-dev libembree-dev libspdlog-dev libtinyobjloader-dev libstb-dev libcli11-dev \
      libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler \
      libgtest-dev libgmock-dev libcpp-httplib-dev libtinygltf-dev libopenexr-dev \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
RUN cmake -S . -B /build -DCMAKE_BUILD_TYPE=Release -DRADIOSITY_BUILD_TESTS=OFF \
 && cmake --build /build -j"$(nproc)" --target radiosity radiosity-server

FROM debian:12-slim
# The shared libraries the two binaries link (apt adds what they depend on).
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libgrpc++1.51 libprotobuf32 libtbb12 libembree3-3 libspdlog1.10 libfmt9 \
      libtinyobjloader2rc10 libstb0 libcpp-httplib0.11 \
      libtinygltf2d libopenexr-3-1-30 libimath-3-1-29 \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --create-home --home-dir /home/radiosity radiosity
COPY --from=build /build/bin/radiosity /build/bin/radiosity-server /usr/local/bin/
USER radiosity
WORKDIR /home/radiosity
EXPOSE 50051
HEALTHCHECK --interval=10s --timeout=3s --start-period=5s --retries=3 \
  CMD ["radiosity", "health", "--server", "127.0.0.1:50051", "--timeout", "2"]
CMD ["radiosity-server", "--listen", "0.0.0.0:50051"]
