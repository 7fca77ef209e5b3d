"""`python -m experiments.NAME` from a checkout: the commands of `cdmjax.commands`.

Each module here is the command of the same name (`experiments.benchmark` is
`cdmjax.commands.benchmark`), so the paper's commands run from the repository's root as
`python -m experiments.evolve`, `python -m experiments.benchmark`, ... This folder is not
installed (an installed cdmjax has the `cdmjax` command and `python -m cdmjax.commands.NAME`),
so no top-level package named `experiments` enters a user's environment.
"""
