from experiments.box_ablation.cli import main

main()
