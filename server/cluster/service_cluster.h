// File: service_cluster.h
// radiosity-server under mpirun (service/cluster_link.h) on a Cluster. Rank 0 serves the
// API with a ServiceLink, which sends the other ranks, in order, what they must do: make
// a scene from its source, drop it, make a replica of a solve from its request and its
// core's state, schedule a change, set a stopping rule, play a batch, drop a replica,
// end. The other ranks run ServeAsReplica instead of a server: they do each in turn, and
// play each batch with rank 0 through an MpiPathShare of the solve's own, so that every
// replica holds, after every batch, the sums rank 0's solve holds.
//
// A rank other than 0 builds each scene on a thread of its own as soon as it is sent, so
// that the batches of the solves already running do not wait for it; a replica of a solve
// on a scene still being built waits for it. A failure on any rank (a scene another rank
// cannot build, out of memory) ends the job with a line naming the rank (MPI_Abort): the
// ranks cannot go on without it.
#pragma once

#include <memory>

#include "cluster/cluster.h"
#include "service/cluster_link.h"
#include "service/limits.h"

namespace rad::cluster {

// Rank 0's link. Destroying it tells the other ranks to end (ServeAsReplica returns).
std::unique_ptr<rad::service::ClusterLink> MakeServiceLink(Cluster& cluster);

// Another rank's part, until rank 0's link ends it; returns the exit status (0). With
// `limits` as rank 0 has them (its scenes' and solves' limits, its threads).
int ServeAsReplica(Cluster& cluster, const rad::service::Limits& limits);

}  // namespace rad::cluster
