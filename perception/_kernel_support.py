"""What the map's compiled kernels share: the ``numba.njit`` options and a prefetch hint.

Used by :mod:`shelfpick.perception._map_kernels` (the hits) and
:mod:`shelfpick.perception._carve_kernel` (the carving).
"""

import warnings

import numba
from llvmlite import ir
from numba.extending import intrinsic


def jit(**options):
    """``numba.njit(cache=True, nogil=True)``, in memory only when no cache folder is writable.

    numba caches next to the source file, else in its user-wide cache folder; when neither can
    be written it raises at decoration, which would make the kernel modules fail to import.
    Division follows numpy's error model (IEEE results, no zero check in the loops), as the
    numpy code the kernels replaced did.
    """
    options.setdefault("error_model", "numpy")

    def decorate(function):
        try:
            return numba.njit(cache=True, nogil=True, **options)(function)
        except RuntimeError as error:
            warnings.warn(
                f"numba cannot cache {function.__name__} on disk ({error}); it is compiled in "
                "memory in every process",
                RuntimeWarning,
                stacklevel=2,
            )
            return numba.njit(nogil=True, **options)(function)

    return decorate


@intrinsic
def prefetch(typing_context, array, index):
    """Hints the CPU to fetch the cache line of ``array.flat[index]`` (LLVM's ``prefetch``, for
    reading, into every cache level). A hint only: it changes no value, and an index past the
    end must not be passed (the address would be formed, not read)."""
    signature = numba.types.void(array, index)

    def codegen(context, builder, signature, arguments):
        data = context.make_array(signature.args[0])(context, builder, arguments[0]).data
        byte_pointer = ir.IntType(8).as_pointer()
        int32 = ir.IntType(32)
        function = builder.module.declare_intrinsic(
            "llvm.prefetch", fnty=ir.FunctionType(ir.VoidType(), [byte_pointer] + [int32] * 3)
        )
        address = builder.bitcast(builder.gep(data, [arguments[1]]), byte_pointer)
        # (address, read, highest locality, data cache)
        builder.call(
            function, [address, ir.Constant(int32, 0), ir.Constant(int32, 3), ir.Constant(int32, 1)]
        )
        return context.get_dummy_value()

    return signature, codegen


@jit(inline="always")
def prefetch_span(array, start, span):
    """Prefetches the cache lines of ``array.flat[start : start + span]`` (float32: 16 a line)."""
    for offset in range(0, span, 16):
        prefetch(array, start + offset)
    prefetch(array, start + span - 1)
