"""The static check: an allow-list over the AST of a reward's source (policy in the package docstring)."""

from __future__ import annotations

import ast
import builtins
import math
import typing

from .outputs import short_reason

SAFE_BUILTINS = frozenset(
    "abs min max sum len range float int bool str enumerate zip dict list tuple set isinstance "
    "round pow divmod any all sorted reversed map filter slice frozenset iter next "
    "ValueError RuntimeError KeyError TypeError AssertionError".split()
)
"""Builtins a reward may use; every other builtin name is rejected statically and absent at run time."""

TYPING_ALLOWED = frozenset({"Dict", "Tuple", "List", "Optional"})

_TORCH_FUNCS = """
abs absolute acos arccos acosh arccosh asin arcsin asinh arcsinh atan arctan atan2 arctan2 atanh arctanh
ceil clamp clip clamp_min clamp_max cos cosh deg2rad rad2deg exp exp2 expm1 floor frac log log10 log1p
log2 logaddexp neg negative pow float_power reciprocal round rsqrt sigmoid sign sgn signbit sin sinh sqrt
square tan tanh trunc fmod remainder add sub subtract mul multiply div divide true_divide floor_divide
maximum minimum fmax fmin hypot lerp erf erfc copysign nan_to_num relu softmax log_softmax logit xlogy
heaviside addcmul addcdiv sinc
eq ne gt ge lt le greater greater_equal less less_equal not_equal isclose allclose equal isnan isinf
isfinite isneginf isposinf logical_and logical_or logical_not logical_xor where bitwise_and bitwise_or
bitwise_not bitwise_xor
sum mean prod max min amax amin aminmax argmax argmin norm std var std_mean var_mean median nanmedian
cumsum cumprod logsumexp count_nonzero nansum nanmean dist dot vdot matmul mm bmm mv einsum inner outer
cross tensordot sort argsort topk cummax cummin diff trace quantile
cat concat concatenate stack hstack vstack dstack split chunk tensor_split reshape flatten squeeze
unsqueeze transpose swapaxes permute t movedim moveaxis gather index_select masked_select narrow roll
flip fliplr flipud tile repeat_interleave broadcast_to broadcast_tensors select take_along_dim unbind
diag diagonal diag_embed tril triu atleast_1d atleast_2d
tensor as_tensor zeros ones full zeros_like ones_like full_like empty empty_like arange linspace
logspace eye scalar_tensor clone
numel is_tensor is_floating_point finfo iinfo result_type promote_types
float16 float32 float64 float double half bfloat16 int8 int16 int32 int64 long int uint8 bool
pi e inf nan Tensor Size device dtype
"""
_NN_FUNCTIONAL_FUNCS = """
relu relu6 leaky_relu elu selu celu gelu silu mish softplus softsign sigmoid tanh hardtanh hardsigmoid
logsigmoid softmax log_softmax normalize cosine_similarity pairwise_distance mse_loss l1_loss
smooth_l1_loss huber_loss pad one_hot tanhshrink
"""
_LINALG_FUNCS = "norm vector_norm matrix_norm cross vecdot det inv solve matmul diagonal"
_SPECIAL_FUNCS = "expit logit erf erfc sinc xlogy log1p expm1 exp2"

TORCH_ALLOWED = frozenset(
    [f"torch.{n}" for n in _TORCH_FUNCS.split()]
    + [f"torch.nn.functional.{n}" for n in _NN_FUNCTIONAL_FUNCS.split()]
    + [f"torch.linalg.{n}" for n in _LINALG_FUNCS.split()]
    + [f"torch.special.{n}" for n in _SPECIAL_FUNCS.split()]
    + [f"math.{n}" for n in dir(math) if not n.startswith("_")]
)
"""Every dotted path rooted at ``torch`` or ``math`` that reward code may use (random ops are
left out on purpose: a reward must not move the global RNG the policy and sim rely on)."""

CONSTANT_PATHS = frozenset(
    {"math.pi", "math.e", "math.tau", "math.inf", "math.nan", "torch.pi", "torch.e", "torch.inf", "torch.nan"}
    | {f"torch.{n}" for n in "float16 float32 float64 float double half bfloat16 int8 int16 int32 int64 long "
       "int uint8 bool".split()}
)
"""The ``torch.``/``math.`` paths a module-level constant or a default argument may name (numbers, dtypes)."""

MODULE_NAMES = frozenset({"torch", "math"})

DENIED_ATTRS = frozenset(
    """storage untyped_storage storage_type data_ptr const_data_ptr mutable_data_ptr numpy
    share_memory_ pin_memory record_stream module_load apply_ map_ map2_ set_ as_subclass as_strided
    as_strided_ new type backward grad_fn retain_grad reinforce format format_map mro with_traceback
    os sys builtins modules subprocess importlib globals locals
    uniform_ normal_ bernoulli bernoulli_ random_ exponential_ geometric_ log_normal_ cauchy_ multinomial""".split()
)
"""Attribute names refused on any object (tensors, dicts, strings, generators). The last line: tensor
methods that draw from the global RNG (the policy's and the simulator's), in place or not."""

_DENIED_ATTR_PREFIXES = ("register", "gi_", "cr_", "ag_", "f_", "tb_", "co_", "func_")

_ALLOWED_NODES: tuple[type[ast.AST], ...] = (
    ast.Module, ast.FunctionDef, ast.arguments, ast.arg, ast.Return, ast.Assign, ast.AugAssign,
    ast.AnnAssign, ast.For, ast.While, ast.If, ast.Expr, ast.Pass, ast.Break, ast.Continue,
    ast.Assert, ast.Raise, ast.Import, ast.ImportFrom, ast.alias, ast.BoolOp, ast.BinOp, ast.UnaryOp,
    ast.Compare, ast.Call, ast.keyword, ast.IfExp, ast.Lambda, ast.Dict, ast.List, ast.Tuple, ast.Set,
    ast.ListComp, ast.DictComp, ast.SetComp, ast.GeneratorExp, ast.comprehension, ast.Subscript,
    ast.Slice, ast.Starred, ast.Name, ast.Attribute, ast.Constant, ast.JoinedStr, ast.FormattedValue,
    ast.NamedExpr, ast.expr_context, ast.boolop, ast.operator, ast.unaryop, ast.cmpop,
)  # fmt: skip

_NODE_REASONS = {
    ast.Global: "'global' is not allowed (a reward keeps no state across calls)",
    ast.Nonlocal: "'nonlocal' is not allowed (a reward keeps no state across calls)",
    ast.Delete: "'del' is not allowed",
}

_CONSTANT_NODES: tuple[type[ast.AST], ...] = (
    ast.Constant, ast.UnaryOp, ast.BinOp, ast.BoolOp, ast.Compare, ast.Tuple, ast.Name, ast.Attribute,
    ast.expr_context, ast.operator, ast.unaryop, ast.boolop, ast.cmpop,
)  # fmt: skip
"""An immutable constant expression: literals, tuples, arithmetic, names (of other constants) and
``CONSTANT_PATHS``; no lists, dicts or sets (they could carry state from one call to the next)."""

MAX_SOURCE_CHARS = 100_000


class UnsafeCodeError(Exception):
    """Reward source that breaks the sandbox policy (or does not parse); the message is the reason."""


def check_source(code: str) -> None:
    """Raise ``UnsafeCodeError`` unless ``code`` follows the policy in the package docstring."""
    if len(code) > MAX_SOURCE_CHARS:
        raise UnsafeCodeError(f"source is {len(code)} characters, the limit is {MAX_SOURCE_CHARS}")
    try:
        tree = ast.parse(code)
    except SyntaxError as e:
        raise UnsafeCodeError(f"syntax error: {short_reason(e.msg, 300)} (line {e.lineno})") from None
    except (ValueError, RecursionError, MemoryError) as e:
        raise UnsafeCodeError(f"does not parse: {type(e).__name__}: {short_reason(e, 300)}") from None
    _check_top_level(tree)
    try:
        _Checker().visit(tree)
    except RecursionError:
        raise UnsafeCodeError("source is nested too deeply") from None


def _fail(node: ast.AST, reason: str) -> typing.NoReturn:
    # A reason quotes names from the source, which may be ~100k characters long: keep it to one short line.
    raise UnsafeCodeError(f"{short_reason(reason, 500)} (line {getattr(node, 'lineno', '?')})")


def _check_constant(node: ast.expr, what: str) -> None:
    for n in ast.walk(node):
        if not isinstance(n, _CONSTANT_NODES):
            _fail(node, f"{what} must be immutable constants (numbers, strings, tuples; no calls, lists, dicts)")
        if isinstance(n, ast.Attribute):
            root, attrs = _dotted(n)
            path = ".".join([root.id, *attrs]) if isinstance(root, ast.Name) else ""
            if path not in CONSTANT_PATHS:
                _fail(node, f"{what} may name only number and dtype constants of torch/math, not '{path or n.attr}'")


def _check_top_level(tree: ast.Module) -> None:
    has_reward = False
    for i, stmt in enumerate(tree.body):
        if isinstance(stmt, ast.FunctionDef):
            has_reward |= stmt.name == "compute_reward"
        elif isinstance(stmt, (ast.Import, ast.ImportFrom)):
            pass
        elif isinstance(stmt, (ast.Assign, ast.AnnAssign)):
            if stmt.value is None:
                _fail(stmt, "top-level annotations need a constant value")
            targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
            names = [n for t in targets for n in (t.elts if isinstance(t, ast.Tuple) else [t])]
            if not all(isinstance(n, ast.Name) for n in names):
                _fail(stmt, "top-level assignments must bind plain names")
            _check_constant(stmt.value, "top-level assignments")
        elif i == 0 and isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
            pass  # module docstring
        else:
            _fail(stmt, f"top-level {type(stmt).__name__} statement; only imports, defs and constants")
    if not has_reward:
        raise UnsafeCodeError("no top-level function 'compute_reward'")


def _check_identifier(node: ast.AST, name: str | None) -> None:
    if name is not None and name.startswith("_") and name != "_":
        _fail(node, f"name '{name}' starts with '_'")


def _dotted(node: ast.Attribute) -> tuple[ast.expr, list[str]]:
    """Split ``a.b.c`` into the root expression and ``["b", "c"]``."""
    attrs: list[str] = []
    cur: ast.expr = node
    while isinstance(cur, ast.Attribute):
        attrs.append(cur.attr)
        cur = cur.value
    return cur, attrs[::-1]


class _Checker(ast.NodeVisitor):
    def generic_visit(self, node: ast.AST) -> None:
        if not isinstance(node, _ALLOWED_NODES):
            _fail(node, _NODE_REASONS.get(type(node), f"{type(node).__name__} is not allowed"))
        super().generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for a in node.names:
            if a.name not in MODULE_NAMES:
                _fail(node, f"import of '{a.name}'")
            if a.asname is not None:
                _fail(node, f"import alias 'as {a.asname}'")

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        allowed = {"math": {n for n in dir(math) if not n.startswith("_")}, "typing": TYPING_ALLOWED}
        if node.level or node.module not in allowed:
            _fail(node, f"import from '{node.module}'")
        for a in node.names:
            if a.name not in allowed[node.module] or a.asname is not None:
                _fail(node, f"import of '{node.module}.{a.name}'" + (f" as {a.asname}" if a.asname else ""))

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        if node.decorator_list:
            _fail(node, "decorators are not allowed")
        if any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in ast.walk(node)):
            _fail(node, "generator functions (yield) are not allowed")
        self._check_binding(node, node.name)
        self._check_defaults(node.args)
        self.generic_visit(node)

    def visit_Lambda(self, node: ast.Lambda) -> None:
        self._check_defaults(node.args)
        self.generic_visit(node)

    def _check_defaults(self, args: ast.arguments) -> None:
        # A mutable default (``cache=[]``) would outlive the call: state across calls.
        for default in [*args.defaults, *(d for d in args.kw_defaults if d is not None)]:
            _check_constant(default, "default arguments")

    def visit_arg(self, node: ast.arg) -> None:
        self._check_binding(node, node.arg)
        self.generic_visit(node)

    def visit_keyword(self, node: ast.keyword) -> None:
        _check_identifier(node, node.arg)
        self.generic_visit(node)

    def visit_Name(self, node: ast.Name) -> None:
        if isinstance(node.ctx, ast.Load):
            _check_identifier(node, node.id)
            if node.id in MODULE_NAMES:
                _fail(node, f"'{node.id}' may only be used as {node.id}.<allowed function>")
            if hasattr(builtins, node.id) and node.id not in SAFE_BUILTINS:
                _fail(node, f"builtin '{node.id}' is not allowed")
        else:
            self._check_binding(node, node.id)

    def visit_Attribute(self, node: ast.Attribute) -> None:
        root, attrs = _dotted(node)
        for a in attrs:
            _check_identifier(node, a)
        if not isinstance(node.ctx, ast.Load):
            # Any object: a class reached through an alias (``T = torch.Tensor; T.sum = f``), a tensor,
            # a function. Assigning or deleting attributes is how a reward would patch shared code.
            _fail(node, f"assignment to attribute '.{node.attr}' (reward code may not set or delete attributes)")
        if isinstance(root, ast.Name) and root.id in MODULE_NAMES:
            path = ".".join([root.id, *attrs])
            if path not in TORCH_ALLOWED:
                _fail(node, f"'{path}' is not an allowed {root.id} function")
            return
        for a in attrs:
            if a in DENIED_ATTRS or a.startswith(_DENIED_ATTR_PREFIXES):
                _fail(node, f"attribute '.{a}' is not allowed")
        self.visit(root)

    def _check_binding(self, node: ast.AST, name: str) -> None:
        _check_identifier(node, name)
        if name in MODULE_NAMES:
            _fail(node, f"rebinding '{name}'")
        if hasattr(builtins, name) and name not in SAFE_BUILTINS:
            _fail(node, f"binding the builtin name '{name}'")
