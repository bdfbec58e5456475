from experiments.repair.cli import main

main()
