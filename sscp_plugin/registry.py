"""Registries of ``sscp_plugin`` (scope ``sscp``).

Every node is a child of the mmengine root registry of the same name: a
config with ``default_scope='sscp'`` finds our modules, other scopes write
``'sscp.<Name>'``. ``locations`` imports the defining modules lazily the
first time a registry builds, so ``custom_imports`` is all a config needs.

Examples:
    >>> TRANSFORMS.scope
    'sscp'
"""
from mmengine.registry import DATA_SAMPLERS as MMENGINE_DATA_SAMPLERS
from mmengine.registry import DATASETS as MMENGINE_DATASETS
from mmengine.registry import EVALUATOR as MMENGINE_EVALUATOR
from mmengine.registry import HOOKS as MMENGINE_HOOKS
from mmengine.registry import LOG_PROCESSORS as MMENGINE_LOG_PROCESSORS
from mmengine.registry import LOOPS as MMENGINE_LOOPS
from mmengine.registry import METRICS as MMENGINE_METRICS
from mmengine.registry import MODEL_WRAPPERS as MMENGINE_MODEL_WRAPPERS
from mmengine.registry import MODELS as MMENGINE_MODELS
from mmengine.registry import \
    OPTIM_WRAPPER_CONSTRUCTORS as MMENGINE_OPTIM_WRAPPER_CONSTRUCTORS
from mmengine.registry import OPTIM_WRAPPERS as MMENGINE_OPTIM_WRAPPERS
from mmengine.registry import OPTIMIZERS as MMENGINE_OPTIMIZERS
from mmengine.registry import PARAM_SCHEDULERS as MMENGINE_PARAM_SCHEDULERS
from mmengine.registry import \
    RUNNER_CONSTRUCTORS as MMENGINE_RUNNER_CONSTRUCTORS
from mmengine.registry import RUNNERS as MMENGINE_RUNNERS
from mmengine.registry import TRANSFORMS as MMENGINE_TRANSFORMS
from mmengine.registry import VISBACKENDS as MMENGINE_VISBACKENDS
from mmengine.registry import VISUALIZERS as MMENGINE_VISUALIZERS
from mmengine.registry import \
    WEIGHT_INITIALIZERS as MMENGINE_WEIGHT_INITIALIZERS
from mmengine.registry import Registry

SCOPE = 'sscp'

DATASETS = Registry(
    'dataset',
    parent=MMENGINE_DATASETS,
    scope=SCOPE,
    locations=['sscp_plugin.datasets'])
DATA_SAMPLERS = Registry(
    'data sampler',
    parent=MMENGINE_DATA_SAMPLERS,
    scope=SCOPE,
    locations=['sscp_plugin.datasets'])
TRANSFORMS = Registry(
    'transform',
    parent=MMENGINE_TRANSFORMS,
    scope=SCOPE,
    locations=['sscp_plugin.datasets.transforms'])
MODELS = Registry(
    'model',
    parent=MMENGINE_MODELS,
    scope=SCOPE,
    locations=['sscp_plugin.models'])
MODEL_WRAPPERS = Registry(
    'model_wrapper',
    parent=MMENGINE_MODEL_WRAPPERS,
    scope=SCOPE,
    locations=['sscp_plugin.models'])
WEIGHT_INITIALIZERS = Registry(
    'weight initializer',
    parent=MMENGINE_WEIGHT_INITIALIZERS,
    scope=SCOPE,
    locations=['sscp_plugin.models'])
METRICS = Registry(
    'metric',
    parent=MMENGINE_METRICS,
    scope=SCOPE,
    locations=['sscp_plugin.evaluation'])
EVALUATOR = Registry(
    'evaluator',
    parent=MMENGINE_EVALUATOR,
    scope=SCOPE,
    locations=['sscp_plugin.evaluation'])
HOOKS = Registry(
    'hook',
    parent=MMENGINE_HOOKS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
LOOPS = Registry(
    'loop',
    parent=MMENGINE_LOOPS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
OPTIMIZERS = Registry(
    'optimizer',
    parent=MMENGINE_OPTIMIZERS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
OPTIM_WRAPPERS = Registry(
    'optim_wrapper',
    parent=MMENGINE_OPTIM_WRAPPERS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
PARAM_SCHEDULERS = Registry(
    'parameter scheduler',
    parent=MMENGINE_PARAM_SCHEDULERS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
VISUALIZERS = Registry(
    'visualizer',
    parent=MMENGINE_VISUALIZERS,
    scope=SCOPE,
    locations=['sscp_plugin.visualization'])
VISBACKENDS = Registry(
    'vis_backend',
    parent=MMENGINE_VISBACKENDS,
    scope=SCOPE,
    locations=['sscp_plugin.visualization'])
# Runner-side nodes, so that building them under default_scope='sscp' does
# not fall back to mmengine's root with a warning.
RUNNERS = Registry(
    'runner',
    parent=MMENGINE_RUNNERS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
RUNNER_CONSTRUCTORS = Registry(
    'runner constructor',
    parent=MMENGINE_RUNNER_CONSTRUCTORS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
OPTIM_WRAPPER_CONSTRUCTORS = Registry(
    'optimizer wrapper constructor',
    parent=MMENGINE_OPTIM_WRAPPER_CONSTRUCTORS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])
LOG_PROCESSORS = Registry(
    'log_processor',
    parent=MMENGINE_LOG_PROCESSORS,
    scope=SCOPE,
    locations=['sscp_plugin.engine'])


def build_in_scope(registry: Registry, cfg, *args, **kwargs):
    """Build ``cfg`` from ``registry`` in the ``sscp`` scope.

    mmengine resolves a bare ``type`` in the *current default scope*; a
    Runner of another scope (``'mmengine'`` is the Runner's default) would
    then look our modules up in its own registry and fail. Pinning
    ``_scope_`` keeps our internal builds (a dataset's pipeline, a model's
    data preprocessor) independent of that global state; a cfg that names
    its own ``_scope_`` and scope-prefixed types (``'mmcv.X'``) still work.

    Examples:
        >>> from sscp_plugin.registry import TRANSFORMS, build_in_scope
        >>> import sscp_plugin  # noqa: F401
        >>> t = build_in_scope(TRANSFORMS, dict(type='LoadLidarScan'))
        >>> type(t).__name__
        'LoadLidarScan'
    """
    if isinstance(cfg, dict) and '_scope_' not in cfg:
        cfg = dict(cfg, _scope_=SCOPE)
    return registry.build(cfg, *args, **kwargs)
