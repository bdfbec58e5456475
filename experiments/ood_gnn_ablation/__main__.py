from experiments.malloc import reexec_with_hugetlb

reexec_with_hugetlb()

from experiments.ood_gnn_ablation.cli import main  # noqa: E402

main()
