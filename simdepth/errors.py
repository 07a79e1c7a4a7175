"""The errors simdepth reports as messages.

Every error a user can cause or fix derives from :class:`SimdepthError`; the command line
(``simdepth.cli``) alone turns one into ``simdepth COMMAND: error: MESSAGE`` and exit status 2,
without a traceback. Library callers catch the specific class (each also derives from the
built-in it refines, e.g. ``ValueError``, so older ``except ValueError`` code still holds):

=======================  ===================================  ===========================
class                    raised by                            also a
=======================  ===================================  ===========================
``UserError``            options and inputs checked by a      —
                         command
``DatasetError``         ``depth.readers.sim``                ``ValueError``
``CheckpointError``      ``depth.networks.weights``           ``ValueError``
``PretrainedModelError`` ``depth.pretrained``                 ``ValueError``
``ImageInputError``      ``depth.estimator``                  ``ValueError``
``MatFileError``         ``depth.readers.matfile``            ``ValueError``
``TrainingCollapsed``    ``depth.training.health``            ``RuntimeError``
``FolderLocked``         ``simdepth.io.RunLock``              ``RuntimeError``
``GLBackendError``       ``envs.gl``                          ``RuntimeError``
``DepthTruthMissing``    ``envs.wrappers``                    ``RuntimeError``
=======================  ===================================  ===========================

:class:`Interrupted` is not an error: a job stopped by SIGINT or SIGTERM after saving what a
resume needs.
"""


class SimdepthError(Exception):
    """A problem the user can fix: printed by the command line as one message, exit status 2."""


class UserError(SimdepthError):
    """A problem with the user's input: printed as one clear message, without a traceback."""


class Interrupted(KeyboardInterrupt):
    """A command stopped by SIGINT or SIGTERM after saving what a ``--resume`` needs; the CLI
    prints the message and exits with ``128 + signum`` (130, 143), as a shell reports it."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum
