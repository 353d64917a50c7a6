# No translation: instruction images are the raw human frames (lower-bound ablation).
name: identity
build:
  _target_: avid_rl.translation.translators.IdentityTranslator
