#ifndef VIBRO_OPENMM_COMMON_DEM_KERNELS_H_
#define VIBRO_OPENMM_COMMON_DEM_KERNELS_H_

/*
 * The CUDA/OpenCL implementation of CalcDEMContactForceKernel, written once against OpenMM's common
 * compute framework (ComputeContext); plugin/platforms/cuda and plugin/platforms/opencl only create
 * it with their context. Design and measurements: docs/gpu.md.
 */

#include "VibroOpenMMKernels.h"
#include "openmm/common/ComputeArray.h"
#include "openmm/common/ComputeContext.h"
#include "openmm/common/ComputeKernel.h"
#include <string>
#include <vector>

namespace VibroOpenMM {

/**
 * DEM contact forces, torques and boundary contact events on a ComputeContext (docs/model.md
 * sections 2-5, 7).
 *
 * Each evaluation builds a cell list of its own (linked lists of square cells at least as wide as
 * the longest contact reach, laid on a torus; no NonbondedUtilities neighbour list, so the context
 * neither sorts tiles nor waits for their count, and does not reorder atoms unless another force
 * asks for a cutoff), then one pair kernel gives every atom one or more work items (the 5 cells of
 * its half shell split between them on small systems) that compute each pair once. Geometry and
 * force law are evaluated in the context's `mixed` precision. Per-particle data follow atom
 * reordering (where another force causes it) through a ReorderListener; the
 * open-contact state is indexed by System particle index and needs none. Events are sampled when
 * the global parameter DEMContactForce::sampleTimeParameter() changes; a device-side key of the last
 * sample makes a repeated evaluation (another force's neighbour-list overflow) sample once only.
 * Finished events stay on the device until drainEvents().
 */
class CommonCalcDEMContactForceKernel : public CalcDEMContactForceKernel {
public:
    /** Open-contact slots per medium particle (contacts with distinct boundary particles at one time). */
    static const int SlotsPerParticle = 8;
    /** Rotating bodies whose (cos, sin) one setDEMRotations launch sets (its argument list). */
    static const int RotationsPerLaunch = 4;
    /** Work items of the pair kernel to aim at when splitting atoms over threads (about what an H100
     * keeps resident at the kernel's register count). */
    static const int SplitTarget = 65536;
    /** Cells of an atom's half shell (the pair kernel's DEM_CELLS): at most this many work items per atom. */
    static const int CellsPerAtom = 5;
    /** Steps the overlap record holds before it grows (it doubles, up to
     * DEMContactForce::MaxOverlapRecordSteps). */
    static const int OverlapRecordCapacity = 4096;
    CommonCalcDEMContactForceKernel(std::string name, const OpenMM::Platform& platform, OpenMM::ComputeContext& cc);
    ~CommonCalcDEMContactForceKernel();
    void initialize(const OpenMM::System& system, const DEMContactForce& force);
    double execute(OpenMM::ContextImpl& context, bool includeForces, bool includeEnergy);
    void copyParametersToContext(OpenMM::ContextImpl& context, const DEMContactForce& force);
    void drainEvents(OpenMM::ContextImpl& context, std::vector<double>& events);
    void getContactState(OpenMM::ContextImpl& context, std::vector<double>& state);
    void setContactState(OpenMM::ContextImpl& context, const std::vector<double>& state);
    void getStepMaxOverlapFractions(OpenMM::ContextImpl& context, std::vector<double>& fractions);
private:
    class ForceInfo;
    class ReorderListener;
    void readParameters(const DEMContactForce& force);
    void uploadParticles();
    void uploadPairTable(const DEMContactForce& force);
    void createKernels(OpenMM::ContextImpl& context);
    /** The overlap record's element of an evaluation at the context's step count now (the record
     * grown to hold it, its length raised to include it). */
    int overlapRecordStep(OpenMM::ContextImpl& context);
    /** Size the torus of cell lists from the atoms' extent now (numCells, cellHead; docs/gpu.md);
     * returns log2 of its columns. */
    int layCellLists();
    /** Set a kernel argument of the `mixed` type (double in mixed and double precision). */
    void setMixedArg(OpenMM::ComputeKernel& kernel, int index, double value);
    void uploadMixed(OpenMM::ComputeArray& array, const std::vector<double>& values);
    void downloadMixed(OpenMM::ComputeArray& array, std::vector<double>& values);
    OpenMM::ComputeContext& cc;
    bool hasInitializedKernels, useDouble, includeElastic;
    int numParticles, numTypes, normalLaw, tangentialLaw, rollingLaw, eventCapacity, threads, energyThreads, blockSize,
        split, numCells;
    // cutoff (mm); candidateReach: the quick test's distance for boundary pairs; cellSize: the side
    // of a cell of the cell list (both mm, from readParameters)
    double cutoff, candidateReach, cellSize;
    // Per particle, System order.
    std::vector<double> radius, normalX, normalY, arcs; // arcs: 9 per particle (setBoundaryArc)
    std::vector<int> type, role, body, segment, rotationSlot;
    std::vector<int> rotatingBodies;
    std::vector<double> angles;
    // Sample bookkeeping, on the host only: the time of the last sample launched and the number of
    // samples launched (the serial of the latest, which the kernels mark the contacts seen with). An
    // evaluation that the context repeats has the same sample time, so it requests no second sample.
    double lastSampleTime;
    bool hasSampled;
    int samples;
    // The overlap record's origin (the context's step count at the last read) and its length (the
    // last element an evaluation wrote + 1), on the host.
    long long overlapOrigin;
    int overlapSteps;
    OpenMM::ComputeArray particleParams, arcStart, arcEnd, particleInfo, radiusRole, rotations, pairParams;
    OpenMM::ComputeArray boundaryBody; // body of each System particle (-1 for media)
    OpenMM::ComputeArray slotPartner, slotSeen, slotA, slotB, slotClose; // open contacts with body surfaces
    OpenMM::ComputeArray touchCount, touchPartner, touchA, touchB, lostCount; // the boundary pairs of a sample
    OpenMM::ComputeArray eventCount, eventIds, eventA, eventB;
    // the overlap record: per step since the last read, the float bits (as an int) of the largest
    // overlap / smaller radius; zeroed at the read, not before each evaluation
    OpenMM::ComputeArray stepOverlap;
    OpenMM::ComputeArray cellHead, cellNext; // cell lists: first atom + 1 of each, next atom + 1 (0: end of the list)
    OpenMM::ComputeArray nextChunk; // the pair kernel's chunks handed out beyond its launch's work groups
    OpenMM::ComputeKernel linkCellsKernel, pairKernel, closeKernel, rotationKernel;
};

} // namespace VibroOpenMM

#endif // VIBRO_OPENMM_COMMON_DEM_KERNELS_H_
