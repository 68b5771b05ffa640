"""``SSCRunner``: mmengine's Runner with strict, content-aware loading.

mmengine loads ``load_from``, ``resume`` and ``tools/test.py``'s checkpoint
non-strictly (missing keys only logged: a wrong file evaluates a random
model). Here every load is strict unless the config says
``checkpoint_strict = False``; the file's layout is told by its content, so
an SSC-Priors release ``.pt`` is converted on the fly (its priors checked
against the pipeline about to run); what cannot fit is refused in one line
naming the file (:mod:`.checkpoint_layouts`). ``sscp-train`` / ``sscp-test``
build it unless the config sets ``runner_type``. The config's formatted
text (yapf, ~0.6 s on 2 cores, wanted by every checkpoint save) is kept
until the config changes.
"""
import copy
from typing import Callable, Optional, Sequence, Tuple, Union

from mmengine.config import Config
from mmengine.model import is_model_wrapper
from mmengine.runner import Runner
from mmengine.runner.checkpoint import (_load_checkpoint,
                                        _load_checkpoint_to_model)

from ..registry import RUNNERS
from ..utils.checkpoint import CheckpointLoadError
from .checkpoint_layouts import (CheckpointMismatchError, adapt_checkpoint,
                                 check_release_priors, check_state_dict_fits,
                                 pipeline_priors)

__all__ = ['SSCRunner', 'checkpoint_strict_of']

# the dataloaders that feed the model in each entry point, first decides
_LOOP_SPLITS = dict(train=('train', 'val'), val=('val', ), test=('test', ))


def checkpoint_strict_of(cfg) -> bool:
    """The config's ``checkpoint_strict`` (True when unset or None).

    Args:
        cfg: A config (dict-like).

    Raises:
        TypeError: the value is not a bool.
    """
    value = cfg.get('checkpoint_strict', None)
    if value is None:
        return True
    if not isinstance(value, bool):
        raise TypeError('config key `checkpoint_strict` must be True, False '
                        f'or None, got {value!r}')
    return value


class _TextCachedConfig(Config):
    """A :class:`~mmengine.config.Config` that formats its text once per
    content: mmengine asks for ``pretty_text`` at every checkpoint save."""

    @property
    def pretty_text(self) -> str:
        key = repr(self.__getstate__())  # all the text depends on
        cached = self.__dict__.get('_sscp_pretty_text')
        if cached is None or cached[0] != key:
            cached = (key, Config.pretty_text.fget(self))
            object.__setattr__(self, '_sscp_pretty_text', cached)
        return cached[1]


@RUNNERS.register_module()
class SSCRunner(Runner):
    """mmengine :class:`~mmengine.runner.Runner`, loading checkpoints
    strictly and by content.

    * **strict by default** — ``load_from``, ``resume`` and ``sscp-test
      CONFIG CKPT`` refuse a file whose keys or shapes differ from the model
      (one line, every rank); ``checkpoint_strict = False`` in the config
      (``--no-strict-load``) restores mmengine's partial load, which logs
      what it skipped;
    * **by content** — an SSC-Priors release checkpoint (``{'model',
      'epoch', 'config'}``) is converted for :class:`SemCityAE` and its
      ``semantics`` / ``visibility`` checked against the prior steps of the
      pipeline about to run (test for ``test()``, val for ``val()``, train
      and val for ``train()``); so is a converted one
      (``tools/convert_checkpoint.py``). A WaffleIron ``{'net': ...}`` file
      loads into ``WaffleIronSegmentor`` only;
    * ``resume`` refuses files without a Runner's training state (a release
      checkpoint, a bare state dict) and says to use ``load_from``.

    Non-strict, a prior mismatch only warns and a release file is renamed
    as far as its keys are known (mmengine logs the rest). Errors are
    :class:`CheckpointMismatchError` (a
    :class:`~sscp_plugin.utils.CheckpointLoadError`).
    """

    def __init__(self, *args, **kwargs) -> None:
        cfg = kwargs.get('cfg')
        if type(cfg) is Config:
            # before mmengine's __init__: it logs, dumps and hands the text
            # to the visualizer (three formattings); its deep copy keeps
            # the class. A shallow copy: the caller's object stays as it is
            cfg = copy.copy(cfg)
            object.__setattr__(cfg, '__class__', _TextCachedConfig)
            kwargs['cfg'] = cfg
        super().__init__(*args, **kwargs)
        if type(self.cfg) is Config:  # its own deep copy
            object.__setattr__(self.cfg, '__class__', _TextCachedConfig)
        self._resuming = False
        self._loop_splits: Tuple[str, ...] = _LOOP_SPLITS['test']

    @property
    def checkpoint_strict(self) -> bool:
        """The config's ``checkpoint_strict`` (default True)."""
        return checkpoint_strict_of(self.cfg)

    def train(self):
        """:meth:`Runner.train`, checking a release checkpoint's priors
        against the train and val pipelines."""
        self._loop_splits = _LOOP_SPLITS['train']
        return super().train()

    def val(self) -> dict:
        """:meth:`Runner.val` (priors checked against the val pipeline)."""
        self._loop_splits = _LOOP_SPLITS['val']
        return super().val()

    def test(self) -> dict:
        """:meth:`Runner.test` (priors checked against the test pipeline)."""
        self._loop_splits = _LOOP_SPLITS['test']
        return super().test()

    def resume(self,
               filename: str,
               resume_optimizer: bool = True,
               resume_param_scheduler: bool = True,
               map_location: Union[str, Callable] = 'default') -> None:
        """:meth:`Runner.resume`, refusing weights-only files."""
        self._resuming = True
        try:
            super().resume(filename, resume_optimizer, resume_param_scheduler,
                           map_location)
        finally:
            self._resuming = False

    def load_checkpoint(
        self,
        filename: str,
        map_location: Union[str, Callable] = 'cpu',
        strict: Optional[bool] = None,
        revise_keys: Sequence = ((r'^module.', ''), )
    ) -> dict:
        """Load ``filename`` into the model, strictly unless configured.

        Args:
            filename: Checkpoint path or URL (mmengine's loaders).
            map_location: Same as :func:`torch.load`.
            strict: None = the config's ``checkpoint_strict`` (True).
            revise_keys: Key rewrites (mmengine's: strip ``module.``).

        Returns:
            The checkpoint in mmengine's layout.

        Raises:
            CheckpointLoadError: unreadable file, or (a
                :class:`CheckpointMismatchError`) one that does not fit.
        """
        strict = self.checkpoint_strict if strict is None else bool(strict)
        try:
            checkpoint = _load_checkpoint(filename, map_location=map_location)
        except FileNotFoundError as e:
            raise CheckpointLoadError(str(e)) from e
        model = self.model.module if is_model_wrapper(
            self.model) else self.model
        checkpoint, release = adapt_checkpoint(checkpoint, model, filename,
                                               strict, self._resuming)
        if release is not None:
            self._check_release_priors(release, filename, strict)
        self.call_hook('after_load_checkpoint', checkpoint=checkpoint)
        if strict:
            check_state_dict_fits(model, checkpoint['state_dict'], filename,
                                  revise_keys)
        checkpoint = _load_checkpoint_to_model(
            model, checkpoint, strict, revise_keys=list(revise_keys))
        self._has_loaded = True
        self.logger.info(f'Load checkpoint from {filename} '
                         f'({"strict" if strict else "non-strict"})')
        return checkpoint

    def _check_release_priors(self, release: dict, filename: str,
                              strict: bool) -> None:
        """The release's priors against the pipelines of this entry point."""
        checked = []
        for split in self._loop_splits:
            priors = pipeline_priors(self.cfg, split)
            if priors is None:
                continue
            try:
                check_release_priors(release['semantics'],
                                     release['visibility'], priors, filename)
            except CheckpointMismatchError as e:
                if strict:
                    raise
                self.logger.warning(f'{e} (checkpoint_strict=False: loading '
                                    'anyway)')
            checked.append(split)
        what = (f"semantics={release['semantics']!r}, "
                f"visibility={release['visibility']!r}, epoch "
                f"{release.get('epoch')}")
        if checked:
            self.logger.info(f'{filename}: SSC-Priors release model ({what})'
                             f'; the {"/".join(checked)} pipeline builds '
                             'that input')
        else:
            self.logger.warning(f'{filename}: SSC-Priors release model '
                                f'({what}); no pipeline config to check its '
                                'input against')
