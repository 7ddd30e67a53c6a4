"""Train vMF-Contact: ``python train.py encoder=pointnext loss=bayes recon=true`` (Hydra overrides).

The same as ``python -m vmfcontact.train``: the configs ship inside the package (``vmfcontact/conf``).
"""

from vmfcontact.train import main

if __name__ == "__main__":
    main()
