from experiments.classifier.cli import main

main()
