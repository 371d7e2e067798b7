# h3d-fenicsx: the 3D-H law as a FEniCSx material, on Debian sid's DOLFINx 0.11.
#
#   docker build -t h3d-fenicsx .
#   docker run --rm --shm-size=1g h3d-fenicsx mpirun -n 2 python demos/triaxial.py
#
# BASE_IMAGE defaults to the official Debian sid image; a host without a
# registry can pass one made from the Debian archive (see .ci/run).
ARG BASE_IMAGE=debian:sid
FROM ${BASE_IMAGE}

ARG DEBIAN_FRONTEND=noninteractive

# The FE stack from Debian. DOLFINx must be 0.11.x to match
# dolfinx-external-operator 0.11.0: sid moves on, so fail loudly if it did.
RUN apt-get update \
 && apt-get install -y --no-install-recommends \
        python3-dolfinx-real python3-numba python3-gmsh python3-matplotlib \
        python3-scipy python3-h5py python3-adios4dolfinx python3-pytest python3-pip python3-venv \
        python3-setuptools \
        python-is-python3 openmpi-bin ca-certificates \
 && rm -rf /var/lib/apt/lists/* \
 && v="$(dpkg-query -W -f='${Version}' python3-dolfinx-real)" \
 && case "$v" in \
        *:0.11.*|0.11.*) echo "python3-dolfinx-real $v: OK" ;; \
        *) echo "ERROR: Debian's python3-dolfinx-real is $v, but h3d-fenicsx needs 0.11.x" \
                "(dolfinx-external-operator 0.11.0 matches DOLFINx 0.11 only)." \
                "Pass an older sid snapshot as BASE_IMAGE or update the pins." >&2; exit 1 ;; \
    esac

# Optional extra CA certificates (an intercepting HTTPS proxy): any *.crt in
# .ci/extra-ca/ of the build context is trusted by pip below.
COPY .ci/extra-ca/ /usr/local/share/ca-certificates/extra/
RUN update-ca-certificates >/dev/null

# One thread per MPI rank; Numba's cache in one place, writable by any user
# (the image's user, or --user of the host to write into a mounted folder);
# Open MPI then runs for that user too, without root flags.
ENV OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    NUMBA_NUM_THREADS=1 \
    NUMBA_CACHE_DIR=/opt/h3d/numba-cache \
    MPLBACKEND=Agg \
    MPLCONFIGDIR=/tmp/matplotlib \
    OMPI_ALLOW_RUN_AS_ROOT=1 \
    OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    PIP_BREAK_SYSTEM_PACKAGES=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_ROOT_USER_ACTION=ignore

# The external operator (pinned) resolves against Debian's DOLFINx, which pip
# sees as fenics-dolfinx 0.11.0.post0; then the package itself.
COPY pyproject.toml README.md /opt/h3d/src/
COPY h3d_fenicsx /opt/h3d/src/h3d_fenicsx
RUN pip install --no-cache-dir dolfinx-external-operator==0.11.0 \
 && pip install --no-cache-dir --no-build-isolation /opt/h3d/src \
 && rm -rf /opt/h3d/src \
 && useradd --create-home --uid 1000 --shell /bin/bash h3d \
 && mkdir -p /opt/h3d/numba-cache /home/h3d/h3d-fenicsx/results \
 && chmod 1777 /opt/h3d/numba-cache

COPY --chown=h3d:h3d demos /home/h3d/h3d-fenicsx/demos
COPY --chown=h3d:h3d meshes /home/h3d/h3d-fenicsx/meshes
COPY --chown=h3d:h3d tests /home/h3d/h3d-fenicsx/tests
COPY --chown=h3d:h3d pyproject.toml /home/h3d/h3d-fenicsx/

USER h3d
WORKDIR /home/h3d/h3d-fenicsx

# Compile the Numba kernels now, not at every run; print the stack in one line.
RUN python -m h3d_fenicsx.warmup \
 && python -c "import sys, dolfinx, ufl, basix, petsc4py, mpi4py, numba, numpy, gmsh, \
h3d_fenicsx as h; from importlib.metadata import version; from mpi4py import MPI; \
print('stack: python', sys.version.split()[0], '| dolfinx', dolfinx.__version__, \
'| ufl', ufl.__version__, '| basix', basix.__version__, '| petsc4py', petsc4py.__version__, \
'| mpi4py', mpi4py.__version__, '|', MPI.Get_library_version().split(',')[0], \
'| numba', numba.__version__, '| numpy', numpy.__version__, '| gmsh', gmsh.__version__, \
'| dolfinx-external-operator', version('dolfinx-external-operator'), \
'| h3d-fenicsx', h.__version__)"

CMD ["bash"]
