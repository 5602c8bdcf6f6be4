"""How the kernel runs: compiled by numba, or interpreted by CPython, the same functions.

njit(fn): numba's njit with the kernel's cache when numba imports with JIT on, otherwise fn.
interpreted(fn): fn run by CPython where numba compiles (engine 'python'): its code, with
globals naming the interpreted kernel functions it calls. A function that must differ when
interpreted names its pure-Python version (py_pow, py_hypot, py_min, py_max below).

The cache: numba recompiles a cached function when its own file changes, not a callee's
(numba/numba#1833), and ties the cache to the source path. Here it is one directory per hash
of all kernel sources, for every copy of the package: an edit of any kernel module
recompiles, and a copy of the same sources (an install tree) loads what another compiled.
"""
from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import types

try:
    import numba
    from numba.core.caching import _CacheLocator, CompileResultCacheImpl, FunctionCache
    from numba.core.dispatcher import Dispatcher
    JIT = not numba.config.DISABLE_JIT
except ImportError:          # numba is optional: everything runs interpreted
    numba = None
    JIT = False

KERNEL_DIR = os.path.dirname(os.path.abspath(__file__))
DEFAULT_COMPILE_SECONDS = 60      # a first compile on a 2-core machine (measured 34-53 s)


def source_hash() -> str:
    """sha256 of every kernel module's name and bytes (16 hex digits)."""
    h = hashlib.sha256()
    for path in sorted(glob.glob(os.path.join(KERNEL_DIR, '*.py'))):
        h.update(os.path.basename(path).encode() + b'\0')
        with open(path, 'rb') as f:
            h.update(f.read() + b'\0')
    return h.hexdigest()[:16]


SOURCE_HASH = source_hash()


def cache_root() -> str:
    """Where the kernel versions' caches live: NUMBA_CACHE_DIR, else numba's user-wide cache."""
    if numba is None:
        return ''
    base = numba.config.CACHE_DIR
    if not base:
        from numba.misc.appdirs import AppDirs
        base = AppDirs(appname='numba', appauthor=False).user_cache_dir
    return os.path.join(base, 'imu_position-kernel')


def cache_dir() -> str:
    return os.path.join(cache_root(), SOURCE_HASH)


# ---- the cache ---------------------------------------------------------------------------------
if JIT:
    class _KernelCacheLocator(_CacheLocator):
        """Every kernel function in cache_dir(), fresh while the kernel sources hash the same."""

        def __init__(self, py_func, py_file):
            self._lineno = py_func.__code__.co_firstlineno

        def get_cache_path(self):
            return cache_dir()

        def get_source_stamp(self):
            return SOURCE_HASH

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    class _KernelCacheImpl(CompileResultCacheImpl):
        _locator_classes = [_KernelCacheLocator]

    class _KernelCache(FunctionCache):
        _impl_class = _KernelCacheImpl


_FALLBACKS: dict = {}        # dispatcher -> its pure-Python version
_TWINS: dict = {}            # dispatcher -> its interpreted twin
_TWIN_GLOBALS: dict = {}     # id(module globals) -> the interpreted twin's globals
_TWIN_MODULES: dict = {}     # kernel module -> its interpreted twin (attributes: the twins)


def njit(fn=None, *, interpreted=None, nogil=False):
    """@njit, @njit(interpreted=pure_python_version) or @njit(nogil=True) (an entry point that
    lets other Python threads run while it does): see the module docstring."""
    if fn is None:
        return lambda f: njit(f, interpreted=interpreted, nogil=nogil)
    if not JIT:
        return interpreted if interpreted is not None else fn
    dispatcher = numba.njit(fn, nogil=nogil)
    try:
        dispatcher._cache = _KernelCache(dispatcher.py_func)   # what cache=True would set
    except RuntimeError:     # no writable cache directory: this process compiles for itself
        pass
    if interpreted is not None:
        _FALLBACKS[dispatcher] = interpreted
    return dispatcher


def interpreted(fn):
    """The kernel function fn as CPython runs it (itself when JIT is off)."""
    if not JIT or not isinstance(fn, Dispatcher):
        return fn
    twin = _TWINS.get(fn)
    if twin is None:
        twin = _FALLBACKS.get(fn)
        if twin is None:
            py = fn.py_func
            twin = types.FunctionType(py.__code__, _twin_globals(py.__globals__), py.__name__,
                                      py.__defaults__, py.__closure__)
            twin.__doc__, twin.__qualname__ = py.__doc__, py.__qualname__
        _TWINS[fn] = twin
    return twin


class _TwinModule:
    """A kernel module as its interpreted functions see it (`levelling.update(...)`)."""

    def __init__(self, namespace: dict):
        self._namespace = namespace

    def __getattr__(self, name):
        try:
            return self._namespace[name]
        except KeyError:
            raise AttributeError(name) from None


def _twin_globals(module_globals: dict) -> dict:
    twin = _TWIN_GLOBALS.get(id(module_globals))
    if twin is None:
        # registered before it is filled: the functions of a module call each other
        twin = _TWIN_GLOBALS[id(module_globals)] = dict(module_globals)
        for name, value in module_globals.items():
            if isinstance(value, Dispatcher):
                twin[name] = interpreted(value)
            elif isinstance(value, types.ModuleType) and value.__name__.startswith(__package__):
                module = _TWIN_MODULES.get(value)
                if module is None:
                    module = _TWIN_MODULES[value] = _TwinModule({})
                    module._namespace = _twin_globals(vars(value))
                twin[name] = module
    return twin


# ---- warm-up bookkeeping -------------------------------------------------------------------------
def _marker() -> str:
    import sys
    return os.path.join(cache_dir(), f'ready-numba{numba.__version__}-py{sys.version_info[0]}'
                        f'{sys.version_info[1]}.json')


def cache_is_ready() -> bool:
    """Whether this kernel version was compiled into the cache here (by this numba and Python)."""
    return JIT and os.path.exists(_marker())


def expected_compile_seconds() -> float:
    """The last compile's duration on this machine, or a default."""
    try:
        with open(os.path.join(cache_root(), 'last-compile.json')) as f:
            return float(json.load(f)['seconds'])
    except (OSError, ValueError, KeyError, TypeError):
        return DEFAULT_COMPILE_SECONDS


KEEP_VERSIONS = 8            # each edit of the kernel makes a version


def mark_ready(seconds: float, compiled: bool) -> None:
    """After a warm-up: the cache is ready (a compile's duration noted); only the most
    recently readied KEEP_VERSIONS versions are kept."""
    import shutil
    try:
        with open(_marker(), 'w') as f:
            json.dump({'seconds': seconds}, f)
        if compiled:
            with open(os.path.join(cache_root(), 'last-compile.json'), 'w') as f:
                json.dump({'seconds': seconds, 'kernel': SOURCE_HASH}, f)
    except OSError:
        return
    versions = sorted((d for d in glob.glob(os.path.join(cache_root(), '*')) if os.path.isdir(d)),
                      key=os.path.getmtime, reverse=True)
    for old in versions[KEEP_VERSIONS:]:
        shutil.rmtree(old, ignore_errors=True)


# ---- what compiled code must do as CPython does -----------------------------------------------
# LLVM turns pow(x, 0.5) into sqrt and pow(x, 2) into x*x, which differ from libm's pow in the
# last bit for some inputs; powf64 is glibc's alias of pow, which LLVM does not recognise.
if JIT:
    _powf64 = numba.types.ExternalFunction('powf64', numba.types.float64(numba.types.float64,
                                                                         numba.types.float64))


def _pow_python(x, y):
    return float(x) ** y


@njit(interpreted=_pow_python)
def py_pow(x, y):
    """x ** y for floats, as CPython computes it (libm pow)."""
    return _powf64(x, y)


@njit
def _split(x):
    t = x * 134217729.0          # Veltkamp: 2**27 + 1
    hi = t - (t - x)
    return hi, x - hi


@njit
def _dl_mul(x, y):
    xh, xl = _split(x)
    yh, yl = _split(y)
    p = xh * yh
    q = xh * yl + xl * yh
    z = p + q
    return z, p - z + q + xl * yl


@njit(interpreted=math.hypot)
def py_hypot(a, b):
    """math.hypot(a, b) as CPython 3.11 computes it (its own vector_norm, not libm's)."""
    a = abs(a)
    b = abs(b)
    if math.isinf(a) or math.isinf(b):
        return math.inf
    if math.isnan(a) or math.isnan(b):
        return math.nan
    mx = a if a > b else b
    if mx == 0.0:
        return mx
    factor = 1.0
    _, e = math.frexp(mx)
    if e < -1023:                 # deep subnormal: CPython rescales by DBL_MIN first
        factor = 2.2250738585072014e-308
        a /= factor
        b /= factor
        mx /= factor
        _, e = math.frexp(mx)
    scale = math.ldexp(1.0, -e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for x in (a, b):
        x *= scale
        ph, pl = _dl_mul(x, x)
        s = csum + ph
        frac2 += (csum - s) + ph
        csum = s
        frac1 += pl
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    ph, pl = _dl_mul(-h, h)
    s = csum + ph
    frac2 += (csum - s) + ph
    csum = s
    frac1 += pl
    x = csum - 1.0 + (frac1 + frac2)
    h += x / (2.0 * h)
    if factor != 1.0:
        return factor * (h / scale)
    return h / scale


@njit(interpreted=min)
def py_min(a, b):
    """Python's min(a, b): the first unless the second is smaller (NaN as Python)."""
    return b if b < a else a


@njit(interpreted=max)
def py_max(a, b):
    return b if b > a else a
