"""Entry points: ``python -m train.mvae``, ``train.embed``, ``train.pretrain``, ``train.transfer``,
``train.evaluate``, ``train.export``."""
