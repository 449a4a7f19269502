# The project's environment as a container image: Debian 13 "trixie" + Debian's python3-dolfinx 0.9.
# Build from the repository root:   docker build -f docker/Dockerfile -t bone-dolfinx .
# Run:                              docker run --rm -it bone-dolfinx make test
#
# The base image is pinned to a dated snapshot of debian:trixie-slim (bump it deliberately, e.g. to
# a newer trixie-YYYYMMDD-slim tag, and re-run make test).
FROM debian:trixie-20251208-slim

ENV DEBIAN_FRONTEND=noninteractive \
    OMPI_ALLOW_RUN_AS_ROOT=1 \
    OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    OMPI_MCA_btl=self,vader \
    OMPI_MCA_rmaps_base_oversubscribe=1 \
    OMPI_MCA_topo=basic \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1

# One package list for all environments; comments and blank lines stripped.  Then the tools trixie
# has no package for (ruff), pinned by hash, as docker/run's rootfs build installs them.
COPY docker/packages.txt docker/requirements-tools.txt /tmp/
RUN apt-get update \
 && apt-get install -y --no-install-recommends $(sed -e 's/#.*//' /tmp/packages.txt) \
 && python3 -m pip install --no-cache-dir --no-deps --require-hashes --only-binary=:all: \
        --break-system-packages --root-user-action=ignore -r /tmp/requirements-tools.txt \
 && rm -rf /var/lib/apt/lists/* /tmp/packages.txt /tmp/requirements-tools.txt

# The project itself.  --no-deps: dolfinx & co. come from Debian and pip must never build them;
# --no-build-isolation: build with Debian's python3-setuptools instead of fetching one.
WORKDIR /opt/bone-dolfinx
COPY . .
# dolfinx's JIT options, as docker/run binds them (a 600 s wait for a form another process compiles)
COPY docker/dolfinx_jit_options.json /root/.config/dolfinx/dolfinx_jit_options.json
RUN python3 -m pip install --no-deps --no-build-isolation --break-system-packages . \
 && cd / && python3 -c "import dolfinx, bone_dolfinx; print('dolfinx', dolfinx.__version__)"

# docker/run (and so make) detects that /usr/bin/python3 has everything and runs natively here.
CMD ["bash"]
