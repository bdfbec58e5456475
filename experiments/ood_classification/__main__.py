from experiments.ood_classification.cli import main

main()
