"""The safe expression language of ``gridjax adapt --control EXPR``.

:func:`parse_expression` compiles an expression in ``x`` and ``y`` (arithmetic,
comparisons, numbers, ``pi``, ``e`` and calls of the jax.numpy functions in
:data:`FUNCTIONS` and :data:`ALIASES`; nothing else) into a JAX-traceable
control function f(x, y) -- f(x, y, z) on a 3D mesh -- (the control function
of 5.3, 9.5 and 7.2);
:func:`check_control` evaluates it once on the nodes.  Both raise
:class:`gridjax.errors.ExpressionError` naming the problem.
"""
from __future__ import annotations

import ast

from ..errors import ExpressionError

#: jax.numpy functions a --control expression may call
FUNCTIONS = tuple(
    "sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh arcsinh arccosh arctanh "
    "exp exp2 expm1 log log1p log2 log10 sqrt cbrt square abs sign floor ceil round "
    "minimum maximum where clip hypot power heaviside logaddexp sinc deg2rad rad2deg "
    "mod fmod".split())
#: other spellings of some of them
ALIASES = {"asin": "arcsin", "acos": "arccos", "atan": "arctan", "atan2": "arctan2",
           "asinh": "arcsinh", "acosh": "arccosh", "atanh": "arctanh", "min": "minimum",
           "max": "maximum", "pow": "power"}
#: constants
CONSTANTS = ("pi", "e")
_VARIABLES = ("x", "y", "z")
_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Compare, ast.Call, ast.Name,
          ast.Load, ast.Constant,
          ast.Add, ast.Sub, ast.Mult, ast.Div, ast.FloorDiv, ast.Mod, ast.Pow,
          ast.USub, ast.UAdd, ast.Invert, ast.BitAnd, ast.BitOr, ast.BitXor,
          ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.Eq, ast.NotEq)
_MAX_EXPR = 2000


def _allowed_names() -> str:
    return ("x, y, z (3D meshes), " + ", ".join(CONSTANTS) + " and the jax.numpy functions "
            + ", ".join(sorted(set(FUNCTIONS) | set(ALIASES))))


def parse_expression(expr: str):
    """Compile a control expression in ``x``, ``y`` (and ``z`` on 3D meshes) into
    ``f(points) -> (n,)``.

    The expression is parsed with :mod:`ast` and only arithmetic, comparisons
    (``&``, ``|``, ``~`` combine them), numbers, the variables ``x``, ``y``, ``z``, the
    constants ``pi``, ``e`` and calls of the jax.numpy functions in
    :data:`FUNCTIONS` (and :data:`ALIASES`) are accepted -- no attributes,
    subscripts, keywords, strings or other names -- so that evaluating it can
    do nothing but arithmetic on arrays.  Integer literals are made floats (no
    unbounded integer powers).  Raises :class:`ExpressionError` naming the
    problem.  The returned function is traceable by JAX.
    """
    import jax.numpy as jnp

    if not isinstance(expr, str) or not expr.strip():
        raise ExpressionError("the control expression is empty")
    if len(expr) > _MAX_EXPR:
        raise ExpressionError(f"the control expression is longer than {_MAX_EXPR} characters")
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError as exc:
        where = f" at column {exc.offset}" if exc.offset else ""
        raise ExpressionError(f"invalid control expression {expr!r}: {exc.msg}{where}") \
            from None
    funcs = set(FUNCTIONS) | set(ALIASES)
    for node in ast.walk(tree):
        if not isinstance(node, _NODES):
            what = type(node).__name__
            hint = (" (attributes are not allowed: write sin(x), not jnp.sin(x))"
                    if isinstance(node, ast.Attribute) else "")
            raise ExpressionError(f"control expression {expr!r}: {what} is not allowed"
                                  f"{hint}; use arithmetic, comparisons and "
                                  "calls such as tanh(20*(x-0.5))")
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in funcs:
                name = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise ExpressionError(f"control expression {expr!r}: unknown function "
                                      f"{name!r}; allowed: {_allowed_names()}")
            if node.keywords:
                raise ExpressionError(f"control expression {expr!r}: keyword arguments "
                                      f"are not allowed (in the call of {node.func.id})")
        elif isinstance(node, ast.Compare) and len(node.ops) > 1:
            raise ExpressionError(f"control expression {expr!r}: chained comparisons are "
                                  "not allowed; write (0.2 < x) & (x < 0.4)")
        elif isinstance(node, ast.Name):
            if node.id not in _VARIABLES and node.id not in CONSTANTS and node.id not in funcs:
                raise ExpressionError(f"control expression {expr!r}: unknown name "
                                      f"{node.id!r}; allowed: {_allowed_names()}")
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ExpressionError(f"control expression {expr!r}: only numbers are "
                                      f"allowed as literals, got {node.value!r}")
            node.value = float(node.value)
    names_used = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)}
    bare = (names_used & funcs) - called
    if bare:
        raise ExpressionError(f"control expression {expr!r}: function {sorted(bare)[0]!r} "
                              "is used without being called")
    code = compile(tree, "<control expression>", "eval")
    namespace = {name: getattr(jnp, name) for name in FUNCTIONS}
    namespace.update({a: getattr(jnp, t) for a, t in ALIASES.items()})
    namespace.update(pi=jnp.pi, e=jnp.e)

    def control(points):
        pts = jnp.asarray(points)
        env = dict(namespace, x=pts[:, 0], y=pts[:, 1])
        if pts.shape[1] > 2:
            env["z"] = pts[:, 2]
        elif "z" in names_used:
            raise ExpressionError(f"control expression {expr!r} uses z, but the mesh is "
                                  f"{pts.shape[1]}D: z is a coordinate of 3D meshes only")
        val = jnp.asarray(eval(code, {"__builtins__": {}}, env), dtype=pts.dtype)  # noqa: S307
        if val.ndim == 0:
            val = jnp.broadcast_to(val, pts[:, 0].shape)
        return val

    control.expression = expr
    return control


def check_control(control, points):
    """Evaluate ``control`` on the nodes once: one finite value per node, or
    :class:`ExpressionError`."""
    import numpy as np
    expr = getattr(control, "expression", "?")
    try:
        val = np.asarray(control(points))
    except ExpressionError:
        raise
    except Exception as exc:  # noqa: BLE001 - any evaluation failure is the user's
        msg = " ".join(str(exc).split())
        raise ExpressionError(f"control expression {expr!r} cannot be evaluated: "
                              f"{type(exc).__name__}: {msg}") from exc
    n = points.shape[0]
    if val.shape != (n,):
        raise ExpressionError(f"control expression {expr!r} gives shape {val.shape}, "
                              f"expected one value per node ({n},)")
    bad = ~np.isfinite(val)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ExpressionError(f"control expression {expr!r} is not finite at node {k} "
                              f"(x = {points[k, 0]:.6g}, y = {points[k, 1]:.6g}): {val[k]}")
    return val
